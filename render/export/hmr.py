"""`hsi-render export-hmr DATASET --out DIR`: the label files BEDLAM ships for human mesh
recovery, one npz per sequence folder and split: DIR/<split>/<name>.npz, with the keys BEDLAM's
data_processing/df_full_body.py writes and train/dataset/dataset.py reads:

  imgname (N,)        the RGB PNG, relative to DATASET (crop_imgname: the crop, relative to DIR)
  center (N, 2), scale (N,)   the person's box: the 22 body joints inside the image, centre and
                      max(side) / 200 x 1.2 (BEDLAM's SCALE_FACTOR_BBOX)
  pose_cam (N, 165)   SMPL-X axis-angle: global_orient in the camera (OpenCV) frame, body 63,
                      jaw 3, leye 3, reye 3, left hand 45, right hand 45 (use_pca=False,
                      flat_hand_mean=True, as BEDLAM's models)
  pose_world (N, 165) the same with global_orient in the dataset's z-up world
  shape (N, B)        betas; trans_cam (N, 3) with cam_ext: the body in the camera frame is
                      SMPL-X(pose_cam, shape, transl = trans_cam + cam_ext[:3, 3]), which is
                      the translation BEDLAM's trainer forms; trans_world (N, 3)
  cam_int (N, 3, 3)   K (OpenCV: pixel centres at integers); cam_ext (N, 4, 4) world_to_camera
  gtkps (N, 55, 3)    the 55 SMPL-X joints projected, (x, y, 1) (BEDLAM's homogeneous form; its
                      trainer reads the first 24)
  gender (N,)         'm', 'f' or 'n'; sub (N,) the sequence; expression (N, E), frame (N,)
  person (N,)         the person's name (labels.json): a frame with several people has a row
                      for each that passes the rule, as BEDLAM's files hold several people per image

A person is exported at a frame by BEDLAM's own label writer's rule: at least MIN_JOINTS_INSIDE
(8) of its 22 body joints project inside the image [0, W] x [0, H] (pixelite1201/BEDLAM,
data_processing/df_full_body_smplx_bedlam2.py, `num_vis_joints < 8: continue`; BEDLAM 1's
df_full_body.py used 12). BEDLAM has no occlusion rule; `--min-joints-visible N` adds one (at
least N of the 22 unoccluded, keypoints.npz visibility 2). `--fps F` keeps every
round(fps / F)-th rendered frame.
"""
from pathlib import Path

import numpy as np

from scenes.errors import InputError
from scenes.io_utils import confined, save_npz

from ..output.dataset import RenderedSequence
from ..output.layout import rendered_folders
from ..output.writers import open_image, write_png

BODY_JOINTS = 22
MIN_JOINTS_INSIDE = 8   # BEDLAM's label writer (module docstring)
MIN_JOINTS_VISIBLE = 0  # BEDLAM's: no occlusion rule
SCALE_FACTOR_BBOX = 1.2
GENDER_CODE = {"male": "m", "female": "f", "neutral": "n"}
POSE_KEYS = ("body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose")


def person_box(joints_2d, width, height):
    """(center, scale, joints inside): BEDLAM's box from the body joints inside the image."""
    inside = (joints_2d[:, 0] >= 0) & (joints_2d[:, 0] <= width) & (joints_2d[:, 1] >= 0) & (joints_2d[:, 1] <= height)
    if not inside.any():
        return None, None, 0
    pts = joints_2d[inside]
    lo, hi = pts.min(0), pts.max(0)
    return (lo + hi) / 2, float(max(hi - lo) / 200.0 * SCALE_FACTOR_BBOX), int(inside.sum())


def full_pose(params, row, global_orient):
    """(165,) BEDLAM's pose vector from smplx_*.npz at `row` with this global_orient."""
    frames = len(params["global_orient"])
    parts = [np.asarray(global_orient, np.float64)]
    for key in POSE_KEYS:
        value = params.get(key)
        width = 63 if key == "body_pose" else (45 if "hand" in key else 3)
        parts.append(np.zeros(width) if value is None or len(value) != frames else np.asarray(value[row], np.float64))
    return np.concatenate(parts)


def _sequence_labels(seq, root, stride, crop, out_dir, min_inside, min_visible):
    """{key: list} of one sequence folder's exported rows: one per person per frame where the
    person passes the rule, frame by frame, people in the sequence's order (None without a
    person's labels)."""
    people = [_PersonLabels(seq, k) for k in range(len(seq.people))]
    people = [p for p in people if p.cam is not None and p.kp is not None]
    if not people:
        return None
    seq.refuse_distortion("BEDLAM's")
    width, height = int(seq.meta["resolution"][0]), int(seq.meta["resolution"][1])
    labels = {k: [] for k in ("imgname", "center", "scale", "pose_cam", "pose_world", "shape", "trans_cam",
                              "trans_world", "cam_int", "cam_ext", "gtkps", "gender", "sub", "expression", "frame",
                              "person")}
    if crop:
        labels["crop_imgname"] = []
    frames = [t for t in seq.frames if any(p.rows(t) is not None for p in people)]
    for t in frames[::stride]:
        for person in people:
            rows = person.rows(t)
            if rows is None:
                continue
            r_kp, r_cam, r_world = rows
            cam, world = person.cam, person.world
            uv, vis = person.kp["joints_2d"][r_kp].astype(np.float64), person.kp["visibility"][r_kp]
            center, scale, inside = person_box(uv[:BODY_JOINTS], width, height)
            if inside < min_inside or int((vis[:BODY_JOINTS] == 2).sum()) < min_visible:
                continue
            if "depth" in person.kp and (np.asarray(person.kp["depth"][r_kp]) <= 0).any():
                continue  # BEDLAM's writer drops a person with any vertex behind the camera: here any joint
            w2c, K = cam["world_to_camera"][r_cam], cam["K"][r_cam]
            image = seq.files.rgb(t)
            labels["imgname"].append(str(image.relative_to(root)))
            labels["center"].append(center)
            labels["scale"].append(scale)
            labels["pose_cam"].append(full_pose(cam, r_cam, cam["global_orient"][r_cam]))
            labels["pose_world"].append(full_pose(world, r_world, world["global_orient"][r_world])
                                        if world is not None else np.full(165, np.nan))
            labels["shape"].append(np.asarray(cam["betas"], np.float64))
            labels["trans_cam"].append(cam["transl"][r_cam] - w2c[:3, 3])
            labels["trans_world"].append(world["transl"][r_world] if world is not None else np.full(3, np.nan))
            labels["cam_int"].append(K)
            labels["cam_ext"].append(w2c)
            labels["gtkps"].append(np.concatenate([uv, np.ones((len(uv), 1))], 1))
            labels["gender"].append(person.gender)
            labels["sub"].append(seq.name)
            labels["expression"].append(cam["expression"][r_cam] if "expression" in cam else np.zeros(0))
            labels["frame"].append(t)
            labels["person"].append(person.name)
            if crop:
                stem = f"{t:06d}" if person.index == 0 else f"{t:06d}_{person.name}"
                labels["crop_imgname"].append(_write_crop(seq.readable(image), (width, height), center, scale, crop,
                                                          out_dir, seq.name, stem))
    return labels


class _PersonLabels:
    """One person's annotation files of a sequence folder, and its rows at a frame."""

    def __init__(self, seq, index):
        self.seq, self.index = seq, index
        self.name = seq.people[index][1]
        self.cam, self.world, self.kp = (seq.annotation(n, index) for n in ("smplx_camera", "smplx_world", "keypoints"))
        if self.cam is not None and (not bool(self.cam.get("flat_hand_mean", True)) or bool(self.cam.get("use_pca", False))):
            raise InputError("hand poses are not full axis-angle with flat_hand_mean (annotations from an older "
                             "hsi-render): re-run `hsi-render annotate`", file=seq.files.annotation("smplx_camera"))
        self.gender = GENDER_CODE.get(str(self.cam.get("gender", "neutral")), "n") if self.cam is not None else "n"

    def rows(self, t):
        """(keypoints row, smplx_camera row, smplx_world row or None) at frame t, or None."""
        r_kp, r_cam = self.seq.row_of("keypoints", t, self.index), self.seq.row_of("smplx_camera", t, self.index)
        if r_kp is None or r_cam is None:
            return None
        return r_kp, r_cam, self.seq.row_of("smplx_world", t, self.index)


def _write_crop(image_path, image_size, center, scale, size, out_dir, name, stem):
    """The person's square box (side 200 x scale, outside the image black), resized to size x size."""
    from PIL import Image

    side = 200.0 * scale
    box = tuple(float(v) for v in (center[0] - side / 2, center[1] - side / 2, center[0] + side / 2,
                                   center[1] + side / 2))
    with open_image(image_path, image_size) as img:
        crop = img.convert("RGB").transform((size, size), Image.Transform.EXTENT, box, Image.Resampling.BILINEAR)
    path = confined(out_dir, "crops", name, f"{stem}.png", what="sequence name")
    write_png(path, np.asarray(crop))
    return str(path.relative_to(out_dir))


def export_hmr(root, out_dir, fps=None, crop=None, min_joints_inside=MIN_JOINTS_INSIDE,
               min_joints_visible=MIN_JOINTS_VISIBLE):
    """Write the label files; returns {file: rows} (a row per visible person and image;
    sequences without a person are skipped).
    A person is kept at a frame with at least `min_joints_inside` of its 22 body joints inside
    the image and `min_joints_visible` of them unoccluded (defaults: BEDLAM's rule)."""
    root, out_dir = Path(root), Path(out_dir)
    folders = rendered_folders(root)
    written = {}
    for folder in folders:
        seq = RenderedSequence(folder)
        stride = 1 if fps is None else max(1, int(round(float(seq.meta.get("fps", 30.0)) / fps)))
        name = "__".join(folder.relative_to(root).parts) or seq.name
        path = confined(out_dir, seq.meta.get("split", "none"), f"{name}.npz", what="split or sequence name",
                        file=seq.files.meta_json)  # checked before any work: a name from a downloaded file
        labels = _sequence_labels(seq, root, stride, crop, out_dir, min_joints_inside, min_joints_visible)
        if labels is None or not labels["imgname"]:
            continue
        for key in ("shape", "expression"):  # people with fewer coefficients: zeros, the same body
            width = max(len(v) for v in labels[key])
            labels[key] = [np.pad(np.asarray(v), (0, width - len(v))) for v in labels[key]]
        save_npz(path, **{k: np.asarray(v) for k, v in labels.items()})
        written[path] = len(labels["imgname"])
    if not written:
        raise InputError("no frame to export: no sequence here has a visible enough person with SMPL-X and "
                         "keypoint annotations", file=root)
    return written
