"""Adapters to the ray engines: Mitsuba start-up and meshes, the exact-ray scenes, Warp geometry queries."""
