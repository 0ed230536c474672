"""One frame's files, encoded and written on two background threads (zlib and OpenEXR release
the GIL), so they overlap the next frame's ray casts; at most MAX_PENDING frames wait."""
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from scenes.io_utils import atomic_path

from . import isp, writers
from .layout import SequenceFiles
from .records import write_record


class FrameWriter:
    """Writes frames of one render (any of its views) by the layout of render/output/layout.py."""

    MAX_PENDING = 3

    def __init__(self, output, depth_range=None, timings=None):
        """output: what to encode (RenderSettings.output: passes, half, exposure); depth_range:
        {sequence folder: (near, far)} of its depth previews (else each frame's own);
        timings: a list that gets each frame's write seconds."""
        self.passes = tuple(output.passes)
        self.half = output.half
        self.exposure = output.exposure
        self.sensor = getattr(output, "sensor", None)
        self._falloff = {}  # intrinsics -> vignetting map
        self.depth_range = {Path(k): v for k, v in (depth_range or {}).items()}
        self.timings = timings if timings is not None else []
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="hsi-writer")
        self._pending = []

    def write(self, root, t, rgb, gt, camera=None, camera_seed=0):
        """Queue frame t's files under the sequence folder `root`; returns the sRGB 8-bit image
        (or None without RGB) for the preview video. camera, camera_seed: the frame's camera
        (vignetting) and the sensor noise's seed, for the camera image."""
        rgb8 = writers.encode_srgb8(rgb, self.exposure) if rgb is not None else None
        while len(self._pending) >= self.MAX_PENDING:
            self._pending.pop(0).result()
        self._pending.append(self._pool.submit(self._write_files, SequenceFiles(root), t, rgb, rgb8, gt))
        if self.sensor is not None and rgb is not None:
            self._pending.append(self._pool.submit(self._write_camera_image, SequenceFiles(root), t, rgb, camera,
                                                   camera_seed))
        return rgb8

    def _write_camera_image(self, files, t, rgb, camera, seed):
        spec = self.sensor
        falloff = None
        if spec.vignetting > 0 and camera is not None:
            key = (camera.intrinsics_key, spec.vignetting)
            if key not in self._falloff:
                self._falloff = {key: isp.vignetting(camera, spec.vignetting)}
            falloff = self._falloff[key]
        image = isp.camera_image(rgb, spec, self.exposure, seed, falloff)
        with atomic_path(files.camera_image(t, spec.jpeg_quality is not None)) as tmp:
            tmp.write_bytes(isp.encode(image, spec.jpeg_quality))

    def flush(self):
        """Wait for every queued file; re-raises the first write error."""
        while self._pending:
            self._pending.pop(0).result()

    def close(self):
        """Wait for every queued file and stop the writer threads."""
        self.flush()
        self._pool.shutdown(wait=True)

    def _write_files(self, files, t, rgb, rgb8, gt):
        t0 = time.perf_counter()
        passes = self.passes
        writers.write_exr(files.exr(t), writers.exr_channels(rgb, gt, passes, self.half))
        if getattr(gt, "amodal", None) is not None:
            writers.write_amodal(files.amodal(t), t, gt.amodal, gt.instance.shape)
            write_record(files.record(t), gt.instance_record)
        if "flow" in passes:
            writers.write_png(files.preview("flow", t), writers.flow_preview(gt.flow_fw))
        if rgb8 is not None:
            writers.write_png(files.rgb(t), rgb8)
        if "depth" in passes:
            writers.write_png(files.preview("depth", t),
                              writers.depth_preview(gt.depth, self.depth_range.get(files.root)))
        if "instance" in passes:
            writers.write_png(files.preview("instance", t), writers.id_palette(gt.instance))
        if "contact" in passes:
            writers.write_png(files.preview("contact", t), writers.contact_overlay(rgb8, gt.contact, gt.part))
        self.timings.append(time.perf_counter() - t0)
