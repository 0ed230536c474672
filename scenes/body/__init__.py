"""The SMPL-X body model, its joint/part layout, and the generated stand-in model."""
