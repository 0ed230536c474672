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
from pathlib import Path

import numpy as np

from scenes.body.smplx_layout import JOINT_INDEX
from scenes.classes import CLASS_TABLE, class_id
from scenes.errors import InputError
from scenes.io_utils import write_json

from ..output.dataset import RenderedSequence
from ..output.layout import rendered_folders
from ..output.writers import rle_json

COCO_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle")
# COCO-17 -> SMPL-X joint (None: SMPL-X has no such joint)
SMPLX_FOR_COCO = (None, "left_eye_smplhf", "right_eye_smplhf", None, None, "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle")
COCO_SKELETON = [[16, 14], [14, 12], [17, 15], [15, 13], [12, 13], [6, 12], [7, 13], [6, 7], [6, 8], [7, 9],
                 [8, 10], [9, 11], [2, 3], [1, 2], [1, 3], [2, 4], [3, 5], [4, 6], [5, 7]]


def _keypoints(seq, person=0):
    """{frame: COCO-17 keypoint row} of one person (index into seq.people)."""
    data = seq.annotation("keypoints", person)
    if data is None:
        return {}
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
    for seq in (RenderedSequence(p) for p in rendered_folders(root)):
        files = seq.files
        class_of = {int(k): v["class"] for k, v in seq.labels["instances"].items()}
        keypoints = {iid: _keypoints(seq, k) for k, (iid, _) in enumerate(seq.people)}  # per person's instance id
        for t in seq.frames:
            frame, exr = seq.frame(t), files.exr(t)
            ids = frame.channel("instance")
            if ids is None:
                raise InputError("no instance channel (render with the instance pass)", file=exr)
            h, w = ids.shape
            image_id = len(images) + 1
            rgb = files.rgb(t)
            images.append({"id": image_id, "width": int(w), "height": int(h), "frame": t,
                           "sequence": seq.name,  # meta.json's, as the index says
                           "folder": str(files.root.relative_to(Path(root))) if files.root != Path(root) else ".",
                           "file_name": str((rgb if rgb.is_file() else exr).relative_to(Path(root)))})
            amodal = {}  # decoded through the frame (its records checked before pycocotools sees them)
            for iid, mask in (frame.amodal or {}).items():
                record = rle_json(mask)
                amodal[iid] = {"size": record["size"], "counts": record["counts"].encode("ascii")}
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
                if t in keypoints.get(iid, {}):  # each person its own annotation and keypoints
                    ann["keypoints"] = keypoints[iid][t]
                    ann["num_keypoints"] = int(sum(1 for v in keypoints[iid][t][2::3] if v > 0))
                annotations.append(ann)
    write_json(out_json, {"info": {"description": "hsi-render export-coco", "version": "1.0"},
                          "images": images, "annotations": annotations, "categories": categories})
    return len(images), len(annotations)
