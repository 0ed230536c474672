"""render: Mitsuba scene, ground-truth passes, writers, CLI and batch rendering.

The public face: what users and tests import (`from render import render_sequence`). The
implementation sits in sub-packages by concern (cli/, pipeline/, pathtrace/, truth/, output/),
whose layers import downwards only: cli -> pipeline -> pathtrace | truth | output -> scenes,
camera, annotate. Names are imported on first use, so the command line starts without loading
every stage.
"""
import importlib

_PUBLIC = {  # module (under render/) -> its public names
    "output.check": ('check_output', 'check_sequence'),
    "export.coco": ('export_coco',),
    "output.frame_writer": ('FrameWriter',),
    "output.layout": ('ALL_PASSES', 'CHANNELS', 'DEFAULT_PASSES', 'SequenceFiles', 'channels_for', 'sequence_folders'),
    "output.records": ('merge_instance_records',),
    "output.dataset": ('Frame', 'RenderedDataset', 'RenderedSequence', 'open_dataset', 'read_index'),
    "output.index": ('build_index',),
    "export.hmr": ('export_hmr',),
    "export.bop": ('export_bop',),
    "export.trumans": ('export_trumans',),
    "output.writers": ('depth_preview', 'encode_srgb8', 'exr_channels', 'palette_colours', 'read_exr', 'write_amodal', 'write_exr'),
    "pathtrace.denoise": ('BORDER', 'Denoiser', 'Guides'),
    "pathtrace.emission": ('directly_visible_emission', 'emitter_pixels'),
    "pathtrace.hidden_emission": ('hidden_direct_emission_integrator',),
    "pathtrace.materials": ('bsdf_for',),
    "pathtrace.rgb": ('frame_seed', 'render_rgb'),
    "pathtrace.scene": ('MitsubaScene', 'merged_parts'),
    "pathtrace.spp_pilot": ('choose_spp', 'relative_mse', 'relative_squared_error'),
    "pipeline.batch": ('BatchOptions', 'discover', 'run_batch'),
    "pipeline.cameras": ('fixed_camera', 'plan_cameras', 'view_cameras'),
    "pipeline.frame": ('FrameRenderer',),
    "pipeline.sequence": ('load_varied', 'prepare_sequence', 'render_preview', 'render_sequence', 'render_views'),
    "pipeline.settings": ('FILMS', 'RenderSettings', 'parse_passes'),
    "truth.motion": ('BACKGROUND', 'OCCLUDED', 'OUTSIDE', 'VISIBLE'),
    "truth.passes": ('GroundTruth', 'cast_ground_truth'),
}
_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name):
    if name not in _MODULE_OF:
        raise AttributeError(f"module 'render' has no attribute '{name}'")
    value = getattr(importlib.import_module(f".{_MODULE_OF[name]}", __name__), name)
    globals()[name] = value  # looked up once
    return value


def __dir__():
    return __all__
