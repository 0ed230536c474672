"""The B.7 planner's settings, apart from the planner: the command line and the render settings
read its defaults without loading the planner (whose ray casting needs Mitsuba and Warp)."""
from dataclasses import dataclass


@dataclass
class PlannerConfig:
    camera_height: float = 1.4        # above the floor, m
    radius: float = 2.0               # ring radius, m
    keyframe_interval: int = 30       # frames
    proposals: int = 20               # per keyframe, evenly spaced in θ
    active_hand_distance: float = 0.20   # m; farther than this from every dynamic object -> right hand
    visible_distance: float = 0.10    # m; first hit within this of the joint counts as visible
    visible_fraction: float = 0.75    # base threshold: this share of the hand's joints
    coverage_weight: float = 1.0
    rotation_weight: float = 0.5      # per radian of camera turn
    facing_sigma: float = 15.0        # frames; smoothing of the human frame
    wall_margin: float = 0.15         # m kept between a pulled-in camera and what blocked it
    min_radius: float = 0.75          # m; a proposal pulled in closer than this is dropped
    width: int = 640
    height_px: int = 480
    fov_x: float = 60.0
