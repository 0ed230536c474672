"""camera: everything about cameras, in one package. The model (pinhole.py: OpenCV K and pose,
camera.json; lens.py: OpenCV lens distortion and the thin lens), hand-held shake (shake.py),
and the visibility-driven keyframe planner of TRUMANS B.7 (planner.py, dp.py, human_frame.py,
trajectory.py, outputs.py). render/pipeline/cameras.py is the one place a sequence's cameras
are built from them (planned, fixed, from a file, per view, with shake and lens).

Public surface: `camera.planner.plan_sequence`, `camera.planner.PlannerConfig`,
`camera.pinhole.PinholeCamera`, `camera.outputs.write_plan`.
"""
