"""annotate: per-vertex contact (TRUMANS B.6), penetration statistics, keypoints, parameters and
per-frame labels.

Public surface: `annotate.contact.ContactAnnotator`, `annotate.penetration`, `annotate.keypoints`,
`annotate.export.annotate_sequence`.
"""
