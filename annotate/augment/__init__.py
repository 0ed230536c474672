"""Motion augmentation (TRUMANS B.5): vary an object (scale or replace it), move the contact
targets with it, blend the offsets smoothly (A2–A6) and re-pose the body with CCD IK.

Public surface: `annotate.augment.pipeline.augment_sequence`.
"""
