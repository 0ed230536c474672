"""camera: the visibility-driven keyframe camera of TRUMANS B.7, plus fixed and user cameras.

Public surface: `camera.planner.plan_sequence`, `camera.planner.PlannerConfig`,
`camera.outputs.write_plan`.
"""
