"""The one per-frame loop: `render` (every view of a sequence) and a batch chunk (frames a..b
of one view) both call render_frames, so what a frame writes cannot differ between them."""
from dataclasses import dataclass, field

from tqdm import tqdm

from scenes.io_utils import check_stop

from ..output.isp import camera_seed
from ..pathtrace.rgb import frame_seed


@dataclass
class FramesRendered:
    """What the loop leaves beside the files: each view's sRGB frames (for its preview video,
    when asked for) and its path-tracing seconds per frame."""
    video: dict = field(default_factory=dict)      # view name -> [sRGB uint8 frames]
    rgb_seconds: dict = field(default_factory=dict)  # view name -> [seconds]


def render_frames(prepared, renderer, writer, roots, frames, contacts=None, keep_video=False, progress=False):
    """Render and queue the files of `frames` for every view of `prepared`, in frame order.
    roots: view name -> its output folder; contacts: {frame: (V,) contact ids} or None. The
    scenes move once per frame (at its first view); each view's camera image gets the frame's
    own sensor seed and its camera's vignetting."""
    names = [view.name for view in prepared.views]
    done = FramesRendered({name: [] for name in names}, {name: [] for name in names})
    sequence, seed = prepared.assembler.sequence.name, renderer.settings.seed
    label = sequence + (f" ({len(names)} views)" if len(names) > 1 else "")
    for t in tqdm(frames, desc=f"render {label}", unit="frame", disable=not progress):
        check_stop()
        frame_cameras = [prepared.cameras[name][t] for name in names]
        vertex_contact = None if contacts is None else contacts[t]
        for view, name in enumerate(names):
            rgb, gt = renderer.render(t, frame_cameras[view], vertex_contact, view=view, frame_cameras=frame_cameras)
            done.rgb_seconds[name].append(renderer.timings.rgb[-1])
            rgb8 = writer.write(roots[name], t, rgb, gt, frame_cameras[view],
                                camera_seed(frame_seed(sequence, t, seed), view))
            if rgb8 is not None and keep_video:
                done.video[name].append(rgb8)
    return done
