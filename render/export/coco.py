"""`hsi-render export-coco DIR --out coco.json`: a rendered sequence (or a batch output of many)
as COCO instances for training code.

One image per rendered frame; one annotation per instance with visible pixels: segmentation
(COCO RLE of the visible mask from the EXR `instance` channel, via pycocotools), bbox, area,
category_id (the class table's id), plus `amodal_segmentation` / `amodal_bbox` / `amodal_area`
where the frame has an amodal mask for it, and `instance_id` (labels.json). The human also gets
COCO-17 keypoints from the SMPL-X joints in annotations/keypoints.npz (COCO visibility: 0 not
labelled or outside the image, 1 occluded, 2 visible). SMPL-X's 55 joints have no nose or ears:
those three are 0 (not labelled). Coordinates are COCO's: pixel corners at integers, so an
OpenCV pixel centre x is x + 0.5.
"""
import json
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import JOINT_INDEX
from scenes.classes import CLASS_TABLE, class_id
from scenes.errors import InputError
from scenes.io_utils import write_json

from ..output.dataset import RenderedSequence
from ..output.layout import SequenceFiles, rendered_folders
from ..output.writers import read_exr, rle_json

COCO_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle")
# COCO-17 -> SMPL-X joint (None: SMPL-X has no such joint)
SMPLX_FOR_COCO = (None, "left_eye_smplhf", "right_eye_smplhf", None, None, "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle")
COCO_SKELETON = [[16, 14], [14, 12], [17, 15], [15, 13], [12, 13], [6, 12], [7, 13], [6, 7], [6, 8], [7, 9],
                 [8, 10], [9, 11], [2, 3], [1, 2], [1, 3], [2, 4], [3, 5], [4, 6], [5, 7]]


def _sequences(root):
    return [SequenceFiles(p) for p in rendered_folders(root)]


def _keypoints(files):
    path = files.keypoints
    if not path.is_file():
        return {}
    with np.load(path) as data:
        frames, uv, vis = data["frames"], data["joints_2d"], data["visibility"]
    out = {}
    for i, t in enumerate(frames):
        row = []
        for name in SMPLX_FOR_COCO:
            if name is None or vis[i, JOINT_INDEX[name]] == 0:
                row += [0.0, 0.0, 0]
            else:
                j = JOINT_INDEX[name]
                row += [float(uv[i, j, 0]) + 0.5, float(uv[i, j, 1]) + 0.5, int(vis[i, j])]
        out[int(t)] = row
    return out


def export_coco(root, out_json):
    """Write the COCO file; returns (images, annotations) counts."""
    from pycocotools import mask as mask_utils

    images, annotations = [], []
    categories = []
    for cid, name, _ in CLASS_TABLE[1:]:
        category = {"id": int(cid), "name": name, "supercategory": "person" if name == "human" else "object"}
        if name == "human":
            category.update(keypoints=list(COCO_KEYPOINTS), skeleton=COCO_SKELETON)
        categories.append(category)
    for files in _sequences(root):
        try:
            labels = json.loads(files.labels_json.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read labels.json ({exc})", file=files.labels_json) from None
        class_of = {int(k): v["class"] for k, v in labels["instances"].items()}

        keypoints = _keypoints(files)
        for t, exr in files.exr_frames():
            try:
                ids = read_exr(exr)["instance"]
            except Exception as exc:  # noqa: BLE001  (any decoder failure is a corrupt file)
                raise InputError(f"cannot read the instance channel ({exc})", file=exr) from None
            h, w = ids.shape
            image_id = len(images) + 1
            rgb = files.rgb(t)
            images.append({"id": image_id, "width": int(w), "height": int(h), "frame": t,
                           "sequence": RenderedSequence(files.root).name,  # meta.json's, as the index says
                           "folder": str(files.root.relative_to(Path(root))) if files.root != Path(root) else ".",
                           "file_name": str((rgb if rgb.is_file() else exr).relative_to(Path(root)))})
            amodal = {}
            amodal_file = files.amodal(t)
            if amodal_file.is_file():
                amodal = {int(k): {"size": v["size"], "counts": v["counts"].encode("ascii")}
                          for k, v in json.loads(amodal_file.read_text())["masks"].items()}
            for iid in np.unique(ids[ids > 0]):
                iid = int(iid)
                if iid not in class_of:
                    raise InputError(f"instance id {iid} is not in labels.json", file=exr)
                segmentation = rle_json(ids == iid)
                rle = {"size": segmentation["size"], "counts": segmentation["counts"].encode("ascii")}
                ann = {"id": len(annotations) + 1, "image_id": image_id, "category_id": class_id(class_of[iid]),
                       "instance_id": iid, "segmentation": segmentation, "area": float(mask_utils.area(rle)),
                       "bbox": [float(x) for x in mask_utils.toBbox(rle)], "iscrowd": 0}
                if iid in amodal:
                    ann["amodal_segmentation"] = {"size": amodal[iid]["size"],
                                                  "counts": amodal[iid]["counts"].decode("ascii")}
                    ann["amodal_area"] = float(mask_utils.area(amodal[iid]))
                    ann["amodal_bbox"] = [float(x) for x in mask_utils.toBbox(amodal[iid])]
                if class_of[iid] == "human" and t in keypoints:
                    ann["keypoints"] = keypoints[t]
                    ann["num_keypoints"] = int(sum(1 for v in keypoints[t][2::3] if v > 0))
                annotations.append(ann)
    write_json(out_json, {"info": {"description": "hsi-render export-coco", "version": "1.0"},
                          "images": images, "annotations": annotations, "categories": categories})
    return len(images), len(annotations)
