"""hsi-render's command line. Each subcommand is a thin layer over the stages' public functions;
every value is checked when it is parsed (values.py). A command imports the stages it runs, so
`--help` and a usage error answer before any renderer is loaded."""
import functools
import logging
import sys
import time
from pathlib import Path

from camera.config import PlannerConfig
from scenes.errors import InputError
from scenes.io_utils import write_json

from ..output.layout import ALL_PASSES, DEFAULT_PASSES, SITE_DIR, SequenceFiles
from ..pathtrace.denoise import DENOISERS, QUALITIES
from ..pipeline.settings import FILMS, RenderSettings, parse_passes
from . import values as v
from .effects_flags import add_effect_options, effects_from_args, joined_values
from .repeats import RepeatedWarnings

EXIT_BAD_INPUT = 2
# commands whose output is whole or absent: a folder one of them made is removed when it fails
WHOLE_OUTPUT_COMMANDS = ("view", "export-hmr", "export-bop", "export-trumans", "export-coco", "export")
EXIT_SIGTERM, EXIT_SIGINT = 143, 130


# Denoised defaults, each the smallest spp whose frame reaches the error of a raw 1024-spp one at
# that command's own resolution (bench default_spp; its figures: bench/RESULTS.md).
DENOISED_SPP = RenderSettings.spp
PREVIEW_DENOISED_SPP = 4
PASSES_HELP = "comma list of " + ",".join(ALL_PASSES) + " (default: " + ",".join(DEFAULT_PASSES) + ")"


def _add_render_options(p, spp=64, res=(RenderSettings.width, RenderSettings.height), denoised_spp=DENOISED_SPP):
    """spp: the default without denoising (--denoise none); denoised frames default to denoised_spp."""
    p.set_defaults(default_res=res, raw_spp=spp, denoised_spp=denoised_spp)
    p.add_argument("--res", type=v.resolution, default=None,
                   help=f"WxH (default: a --camera file's own size, else {res[0]}x{res[1]}); a camera "
                        "file of another size is rescaled to it")
    p.add_argument("--spp", type=v.spp_value, default=None,
                   help=f"samples per pixel for RGB (default: {denoised_spp} denoised, {spp} with --denoise none), or "
                        "'auto' (with --target-error: a per-sequence pilot picks it)")
    p.add_argument("--target-error", type=v.finite_float(0.0, inclusive=False), default=None, metavar="E",
                   help="--spp auto: the relative MSE the (denoised) frame must reach")
    p.add_argument("--seed", type=v.int_at_least(0), default=RenderSettings.seed,
                   help="seeds the sampler (with the sequence name and frame), the variation draw and the effects' noise")
    p.add_argument("--max-depth", type=v.int_at_least(1), default=RenderSettings.max_depth, help="path length limit")
    p.add_argument("--variant", type=v.variant, default=RenderSettings.variant,
                   help="Mitsuba variant: " + ", ".join(v.SUPPORTED_VARIANTS) + " (cuda_*: NVIDIA GPU)")
    p.add_argument("--exposure", type=v.finite_float(-30, 30), default=RenderSettings.exposure, help="stops, for the PNGs")
    p.add_argument("--threads", type=v.int_at_least(1), default=None,
                   help="Dr.Jit threads (default: all cores; batch: cores / workers; batch --ray: the CPUs each task asks "
                        "Ray for and runs, default 1)")
    p.add_argument("--camera", type=v.existing_path, default=None, help="camera.json to use instead of the planner")
    p.add_argument("--denoise", choices=DENOISERS, default=RenderSettings.denoise,
                   help="denoise the RGB in linear HDR (oidn, the default: CPU/CUDA; optix: cuda_* variants; "
                        "none: the raw estimate)")
    p.add_argument("--denoise-quality", choices=QUALITIES, default=RenderSettings.denoise_quality,
                   help="OIDN's quality: balanced and fast are faster than high, at more error (bench/RESULTS.md)")
    p.add_argument("--film", choices=FILMS, default=RenderSettings.rfilter,
                   help="the film's reconstruction filter, the same with and without --denoise (default box: each "
                        "pixel averages its own samples; gaussian: softer, noise correlated across pixels)")
    p.add_argument("--half", action="store_true",
                   help="half floats in the EXR for RGB, normals, flow, scene flow (depth stays float32, ids uint32)")
    p.add_argument("--amodal", default="", metavar="NAMES",
                   help="static instances (comma list) that get amodal masks too; dynamic ones and the human always do")
    p.add_argument("--variation", type=v.existing_path, default=None, metavar="FILE.yaml",
                   help="seeded appearance/lighting/camera variation for every sequence (else the manifest's block)")
    p.add_argument("--views", type=v.existing_path, default=None, metavar="FILE.yaml",
                   help="multi-view: adaptive/alternative/fixed/stereo views (else the manifest's `views:`)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_effect_options(p)


def settings_from_args(args, passes=None):
    """RenderSettings of a parsed render/demo/batch/preview command line."""
    w, h = args.res or args.default_res
    if (args.spp == "auto") != (args.target_error is not None):
        raise InputError("--spp auto and --target-error E go together", field="--spp")
    spp = args.spp
    if spp is None:
        spp = args.denoised_spp if args.denoise != "none" else args.raw_spp
    elif spp == "auto":
        spp = 16  # replaced by the pilot's choice
    return RenderSettings(width=w, height=h, explicit_resolution=args.res is not None, spp=spp,
                          target_error=args.target_error, denoise=args.denoise, denoise_quality=args.denoise_quality,
                          rfilter=args.film,
                          max_depth=args.max_depth, seed=args.seed, variant=args.variant, exposure=args.exposure,
                          threads=args.threads, passes=parse_passes(passes) if passes else DEFAULT_PASSES,
                          half=args.half, variation=None if args.variation is None else str(args.variation),
                          views=None if args.views is None else str(args.views),
                          amodal_instances=tuple(n.strip() for n in args.amodal.split(",") if n.strip()),
                          camera_effects=effects_from_args(args),
                          effects_file=None if args.effects is None else str(args.effects),
                          progress=not args.quiet)


def cmd_demo(args):
    from scenes.demo import write_demo_sequence

    from ..pipeline.sequence import render_sequence

    out = Path(args.out)
    t0 = time.perf_counter()
    manifest = write_demo_sequence(out / "sequence", frames=args.frames)
    print(f"demo sequence: {manifest}")
    settings = settings_from_args(args, args.passes)
    render_sequence(manifest, out / "render", settings)
    print(f"rendered {args.frames} frames in {time.perf_counter() - t0:.1f} s")
    render = out / "render"
    print(f"outputs under {render}/:\n  rgb/*.png, exr/*.exr (all channels), preview.mp4, preview/{{depth,instance,"
          f"contact}}/*.png\n  camera.json, camera_plan.json, plots/*.png, labels.json, meta.json, "
          f"annotations/ (contact.npz, penetration.json, keypoints.npz, smplx_*.npz, …)")


def cmd_render(args):
    from ..pipeline.sequence import render_sequence

    frames = range(*args.frames) if args.frames else None
    meta = render_sequence(args.sequence, args.out, settings_from_args(args, args.passes), frames=frames,
                           camera_file=args.camera)
    if args.quiet:
        print(f"wrote {args.out}")
        return
    timings, (first, last) = meta["timings"], meta["frames"]
    per_frame = sum(timings[k]["mean_s"] for k in ("update", "ground_truth", "rgb"))
    print(f"wrote {args.out}: {last - first + 1} frame(s), {per_frame:.2f} s a frame (meta.json: every timing)")


def cmd_preview(args):
    from ..pipeline.sequence import render_preview

    path = render_preview(args.sequence, args.frame, args.out, settings_from_args(args), camera_file=args.camera)
    print(f"wrote {path}")


def cmd_export(args):
    from render.export.gltf import export_frame

    from ..pipeline.sequence import load_varied

    # the world `render` sees for the same --seed and --variation: drawn people, appearance, all
    assembler, _, _ = load_varied(args.sequence, RenderSettings(seed=args.seed, variation=args.variation))
    if not 0 <= args.frame < assembler.frames:
        raise InputError(f"frame {args.frame} outside 0..{assembler.frames - 1}", file=args.sequence, frame=args.frame)
    print(f"wrote {export_frame(assembler, args.frame, args.out)}")


def cmd_export_coco(args):
    from ..export.coco import export_coco

    images, annotations = export_coco(args.dir, args.out)
    print(f"wrote {args.out}: {images} image(s), {annotations} annotation(s)")


def cmd_export_hmr(args):
    from ..export.hmr import export_hmr

    written = export_hmr(args.dataset, args.out, fps=args.fps, crop=args.crop,
                         min_joints_inside=args.min_joints_inside, min_joints_visible=args.min_joints_visible)
    for path, rows in written.items():  # a row per visible person per image, BEDLAM's layout
        print(f"wrote {path}: {rows} row(s) (one per visible person and image)")


def cmd_export_rerun(args):
    from ..export.rerun import export_rerun

    result = export_rerun(args.dataset, args.out, progress=not args.quiet)
    print(f"wrote {args.out}: {result['frames']} frame(s), {len(result['entities'])} entities (open it with `rerun {args.out}`)")


def cmd_export_bop(args):
    from ..export.bop import export_bop

    written = export_bop(args.dataset, args.out)
    for path, annotations in written.items():
        print(f"wrote {path}: {annotations} object annotation(s)")


def cmd_export_trumans(args):
    from ..export.trumans import export_trumans

    from ..export.trumans import read_action_map

    action_map = None if args.action_map is None else read_action_map(args.action_map)
    report = export_trumans(args.dataset, args.out, append=args.append, progress=not args.quiet, action_map=action_map)
    differs = {name: seg["body_differs"] for name, seg in report["segments"].items() if seg["body_differs"]}
    for name, notes in differs.items():
        print(f"{name}: {'; '.join(notes)}")
    print(f"wrote {args.out}: {len(report['segments'])} segment(s), {report['rows']} frame(s) in the release")


def cmd_index(args):
    from ..output.index import build_index

    path, rows = build_index(args.dir, workers=args.workers, progress=not args.quiet)
    print(f"wrote {path}: {rows} frame(s)")


def cmd_view(args):
    from ..view.serve import bind, serve
    from ..view.site import build_site

    site_dir = args.out if args.out is not None else Path(args.dir) / SITE_DIR
    server = bind(site_dir, args.serve, args.host) if args.serve is not None else None
    try:
        index = build_site(args.dir, args.out, max_width=args.width, fmt=args.format, quality=args.quality,
                           progress=not args.quiet, readout=not args.no_readout)
    except BaseException:
        if server is not None:
            server.server_close()
        raise
    print(f"wrote {index} (open it in a browser; file:// works)")
    if server is not None:
        serve(server, index.parent)


def cmd_import_trumans(args):
    from scenes.importers.trumans import import_trumans

    paths = import_trumans(args.root, args.out, args.model, args.segment, args.scene, args.scene_id, args.splits)
    for p in paths:
        print(f"wrote {p}")


def cmd_import_dataset(args):
    from scenes.importers.hsi_datasets.import_takes import import_dataset

    for path in import_dataset(args.dataset, args.source, args.out, args.model):
        print(f"wrote {path}")


def cmd_schema(args):
    """The manifest's JSON Schema on stdout (`hsi-render schema > sequence.schema.json`)."""
    from scenes.sequence.manifest_reference import markdown_reference, schema_text

    sys.stdout.write(markdown_reference() + "\n" if args.markdown else schema_text())


def cmd_rooms(args):
    import json

    from scenes.importers.front3d import room_summaries
    from scenes.importers.front3d_house import read_house

    rows = room_summaries(read_house(args.house))
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    width = max([len("room")] + [len(r["room"]) for r in rows])
    kinds = max([len("type")] + [len(r["type"]) for r in rows])
    print(f"{'room':<{width}}  {'type':<{kinds}}  {'size (m)':>13}  {'floor m2':>8}  furniture")
    for r in rows:
        size = f"{r['size_m'][0]:.2f} x {r['size_m'][1]:.2f}"
        print(f"{r['room']:<{width}}  {r['type']:<{kinds}}  {size:>13}  {r['floor_area_m2']:>8.2f}  {r['furniture']}")
    print(f"{len(rows)} room(s); name them in a manifest's `scene: {{front3d: ..., rooms: [...]}}`")


def cmd_camera(args):
    from camera.outputs import write_plan
    from camera.pinhole import cameras_json
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence

    from ..pipeline.cameras import plan_cameras

    assembler = SceneAssembler(load_sequence(args.sequence))
    w, h = args.res
    request = RenderSettings(width=w, height=h, camera_radius=args.radius, camera_height=args.height,
                             variant=args.variant)
    cameras, result = plan_cameras(assembler, request, keyframe_interval=args.keyframe_interval,
                                   proposals=args.proposals)  # render's own builder of planned cameras
    if result is None:
        raise InputError("the planner follows a human: this sequence has none", file=args.sequence, field="human")
    write_plan(args.out, result, assembler, plot=args.plot)
    files = SequenceFiles(args.out)
    write_json(files.camera_json, cameras_json(cameras))
    print(f"wrote {files.camera_json}, {files.camera_plan.name}" + (f", {files.plots.name}/" if args.plot else ""))


def cmd_annotate(args):
    from annotate.contact import ContactConfig
    from annotate.export import annotate_sequence
    from scenes.assembler import SceneAssembler
    from scenes.sequence.manifest import load_sequence
    from camera.pinhole import cameras_for_frames

    assembler = SceneAssembler(load_sequence(args.sequence))
    cameras = None
    camera_file = args.camera or SequenceFiles(args.out).camera_json
    if Path(camera_file).is_file():
        cameras = cameras_for_frames(camera_file, range(assembler.frames))
    config = ContactConfig(distance_threshold=args.distance, angle_threshold_deg=args.angle)
    annotate_sequence(assembler, args.out, cameras, config=config, variant=args.variant, progress=not args.quiet)
    files = SequenceFiles(args.out)
    write_json(files.labels_json, assembler.sequence.labels())  # contact ids are instance ids: named beside them
    print(f"wrote {files.annotations}/" + ("" if cameras else f" (no {files.camera_json.name}: no "
                                           f"{files.keypoints.name} or {files.annotation('smplx_camera').name})"))


def cmd_batch(args):
    from ..pipeline.batch import BatchOptions, print_summary, run_batch

    options = BatchOptions(render=settings_from_args(args, args.passes), chunk=args.chunk, workers=args.workers,
                           recycle=args.recycle, force=args.force, progress=not args.quiet)
    summary = run_batch(args.dataset, args.out, options, args.split, args.ray)
    print_summary(summary)
    return 1 if summary["failures"] else 0


def cmd_check(args):
    from ..output.check import check_output

    seq_dirs, problems = check_output(args.out)
    for problem in problems:
        print(problem)
    print(f"checked {len(seq_dirs)} sequence(s): {len(problems)} problem(s)")
    return 1 if problems else 0


def cmd_augment(args):
    from annotate.augment.pipeline import augment_sequence

    manifest, report = augment_sequence(args.sequence, args.object, args.out, scale=args.scale,
                                        replace=args.replace, window=args.window)
    for event in report["events"]:
        print(f"{event['joint']} frames {event['frames'][0]}-{event['frames'][1]}: "
              f"{event['distance_before_ik_m']['max'] * 100:.1f} cm -> {event['distance_after_ik_m']['max'] * 100:.1f} cm "
              f"from target")
    kept = report["contact_kept"]
    rule = sum(e["frames_meeting_rule"] for e in kept["events"])
    frames = sum(e["event_frames"] for e in kept["events"])
    print(f"contact kept: {kept['kept_fraction'] * 100:.0f} % of the original hand-contact vertices; "
          f"{rule}/{frames} event frames meet the 3-vertex rule")
    for miss in report["unreached"]:
        print(f"{miss['joint']} ({miss['role']}): up to {miss['max_distance_m'] * 100:.1f} cm off in "
              f"{len(miss['frames'])} frame(s)")
    print(f"wrote {manifest} (+ augment_report.json, augment_steps.png); {len(report['events'])} contact event(s)")
    if args.strict and report["unreached"]:
        print("hsi-render: augment --strict: IK left joints off their targets (see augment_report.json, "
              "`unreached`)", file=sys.stderr)
        return 1


def build_parser():
    parser = v.OneLineParser(prog="hsi-render", description="Physically based renders of human-scene interaction "
                             "sequences with exact ground truth: render, batch, check and export datasets.",
                             formatter_class=v.DefaultsShown)
    parser.add_argument("-v", "--verbose", action="store_true", help="log what each stage does")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=v.OneLineParser)
    sub.add_parser = functools.partial(sub.add_parser, formatter_class=v.DefaultsShown)
    _add_render_commands(sub)
    _add_dataset_commands(sub)
    _add_export_commands(sub)
    _add_stage_commands(sub)
    return parser


def _add_render_commands(sub):
    """demo, render, batch, preview: the commands that path-trace."""
    p = sub.add_parser("demo", help="generate and render the embedded demo")
    p.add_argument("--out", required=True, type=Path, help="folder for the demo's sequence/ and render/")
    p.add_argument("--frames", type=v.int_at_least(2), default=120, help="how many frames the demo has (a count)")
    p.add_argument("--passes", default=None, help=PASSES_HELP)
    _add_render_options(p, spp=16, res=(320, 240))
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("render", help="render a sequence: RGB + ground truth + annotations")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--out", required=True, type=Path, help="the render's folder (layout: README, 'Outputs')")
    p.add_argument("--frames", type=v.frame_range, default=None,
                   help="a frame range A:B (frames A..B-1; default: every frame)")
    p.add_argument("--passes", default=None, help=PASSES_HELP)
    _add_render_options(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("batch", help="render a whole dataset: parallel, resumable")
    p.add_argument("dataset", type=v.existing_path, help="folder (searched recursively) or index file of manifests")
    p.add_argument("--out", required=True, type=Path, help="the batch's folder: one sequence folder each, summary.json")
    p.add_argument("--split", choices=("train", "val", "test", "all"), default="all",
                   help="render only the manifests of this split")
    p.add_argument("--workers", type=v.int_at_least(1), default=None,
                   help="local: worker processes (default 1), each with cores / workers Dr.Jit threads; --ray: a cap on "
                        "tasks in flight (default: two per task slot of the cluster)")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="'auto', an address, or 'local' (start one)")
    p.add_argument("--chunk", type=v.int_at_least(1), default=30, help="frames per work unit")
    p.add_argument("--recycle", type=v.int_at_least(1), default=4, help="sequences per worker process before it is replaced")
    p.add_argument("--force", action="store_true", help="re-render what is already complete")
    p.add_argument("--passes", default=None, help=PASSES_HELP)
    _add_render_options(p)
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("preview", help="one RGB frame as a PNG")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--frame", type=v.int_at_least(0), required=True, help="the frame to render")
    p.add_argument("--out", required=True, type=Path, help="the PNG to write")
    _add_render_options(p, spp=16, denoised_spp=PREVIEW_DENOISED_SPP)
    p.set_defaults(func=cmd_preview)


def _add_dataset_commands(sub):
    """augment, check, export-coco, export, import-trumans: datasets in and out."""
    p = sub.add_parser("augment", help="vary an object and re-target the motion (TRUMANS B.5)")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--object", required=True, help="instance name of a rigid or static object")
    p.add_argument("--scale", type=v.scale, default=1.0, help="uniform factor or sx,sy,sz")
    p.add_argument("--replace", type=v.existing_path, default=None, help="replacement mesh of the same class")
    p.add_argument("--window", type=v.int_at_least(1), default=30, help="W of A3, frames")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when IK leaves a wrist more than 5 mm off its target (or the other wrist off its place)")
    p.add_argument("--out", required=True, type=Path, help="folder of the augmented sequence (manifest and report)")
    p.set_defaults(func=cmd_augment)

    p = sub.add_parser("check", help="verify a render/batch output folder")
    p.add_argument("out", type=Path, help="a render, multi-view render or batch output folder")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("export-coco", help="a render/batch output as COCO instances (RLE masks, boxes, keypoints)")
    p.add_argument("dir", type=v.existing_path, help="a rendered sequence folder, or a batch output")
    p.add_argument("--out", required=True, type=Path, help="the COCO JSON file to write")
    p.set_defaults(func=cmd_export_coco)

    p = sub.add_parser("export", help="one assembled frame as glTF (.glb)")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--frame", type=v.int_at_least(0), required=True, help="the frame to export")
    p.add_argument("--out", required=True, type=Path, help="the .glb file to write")
    p.add_argument("--seed", type=v.int_at_least(0), default=RenderSettings.seed,
                   help="the variation draw's seed: the same world (drawn people too) as `render --seed`")
    p.add_argument("--variation", type=v.existing_path, default=None, metavar="FILE.yaml",
                   help="a variation YAML (else the manifest's block), as for `render`")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("import-trumans", help="TRUMANS data -> sequence manifests")
    p.add_argument("root", type=v.existing_path, help="a TRUMANS release folder, or one segment's _smplx_results.pkl")
    p.add_argument("--out", required=True, type=Path, help="folder for the sequence manifests (one per segment)")
    p.add_argument("--segment", default=None, help="import only this segment (its name)")
    p.add_argument("--model", default="standin", help="SMPL-X model file, or 'standin'")
    p.add_argument("--scene", type=v.existing_path, default=None, help="scene mesh for segment pickles")
    p.add_argument("--scene-id", type=v.int_at_least(0), default=None,
                   help="the TRUMANS scene number, which picks the split (B.2)")
    p.add_argument("--splits", type=v.splits, default=None, help="e.g. train=1-70,val=71-80,test=91-100")
    p.set_defaults(func=cmd_import_trumans)

    for dataset, what in (("omomo", "an OMOMO .p (joblib) of many sequences"), ("grab", "a GRAB folder (grab/s*/*.npz)")):
        p = sub.add_parser(f"import-{dataset}", help=f"{dataset.upper()} -> one sequence manifest per take")
        p.add_argument("source", type=v.existing_path, help=what)
        p.add_argument("--out", required=True, type=Path, help="folder for <take>/sequence.yaml")
        p.add_argument("--model", default="standin", help="SMPL-X model file, or 'standin'")
        p.set_defaults(func=cmd_import_dataset, dataset=dataset)

    p = sub.add_parser("rooms", help="the rooms of a 3D-FRONT house: type, floor size, furniture count")
    p.add_argument("house", type=v.existing_path, help="a 3D-FRONT house JSON")
    p.add_argument("--json", action="store_true", help="one JSON list instead of the table")
    p.set_defaults(func=cmd_rooms)

    p = sub.add_parser("schema", help="the sequence manifest's JSON Schema (for editors), or its reference page")
    p.add_argument("--markdown", action="store_true", help="the reference page (Markdown) instead of the JSON Schema")
    p.set_defaults(func=cmd_schema)


def _rendered_output(p, name="dataset"):
    p.add_argument(name, type=v.existing_path, help="a rendered sequence folder, a multi-view render, or a batch output")


def _add_export_commands(sub):
    """index, export-hmr, export-bop, export-trumans, view: rendered datasets for trainers and people."""
    p = sub.add_parser("export-hmr", help="BEDLAM-style HMR label files (one npz per sequence and split)")
    _rendered_output(p)
    p.add_argument("--out", required=True, type=Path, help="folder for <split>/<sequence>.npz (and crops/)")
    p.add_argument("--fps", type=v.finite_float(0.0, inclusive=False), default=None,
                   help="keep every round(sequence fps / FPS)-th rendered frame (default: all)")
    p.add_argument("--crop", type=v.int_at_least(8), default=None, metavar="PX",
                   help="also write each person's square crop, PX x PX (crop_imgname)")
    p.add_argument("--min-joints-inside", type=v.int_at_least(1), default=8, metavar="N",
                   help="keep a person with at least N of its 22 body joints inside the image "
                        "(default: %(default)s, BEDLAM's label writer)")
    p.add_argument("--min-joints-visible", type=v.int_at_least(0), default=0, metavar="N",
                   help="and at least N of them unoccluded (default: %(default)s, BEDLAM has no such rule)")
    p.set_defaults(func=cmd_export_hmr)

    p = sub.add_parser("export-rerun", help="a rendered sequence as a Rerun recording (.rrd) for 3-D inspection")
    _rendered_output(p)
    p.add_argument("--out", required=True, type=Path, help="the recording to write (FILE.rrd)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_export_rerun)

    p = sub.add_parser("export-bop", help="the objects in BOP's layout (models, masks, depth, poses)")
    _rendered_output(p)
    p.add_argument("--out", required=True, type=Path, help="the BOP dataset's folder (models/, <split>_pbr/)")
    p.set_defaults(func=cmd_export_bop)

    p = sub.add_parser("export-trumans", help="the TRUMANS release layout its trainer reads (y-up, 30 fps)")
    _rendered_output(p)
    p.add_argument("--out", required=True, type=Path, help="the release's folder (Data_release/)")
    p.add_argument("--append", action="store_true", help="add to an existing release (norm.npy, idx_start recomputed)")
    p.add_argument("--action-map", type=Path, default=None, metavar="FILE",
                   help="YAML/JSON {action name: TRUMANS label or null} over the default word match "
                        "(an action takes the label all of whose words its name has: 'lift bottle' -> bottle)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_export_trumans)

    p = sub.add_parser("index", help="DIR/index.parquet: one row per rendered frame (select frames with pandas/DuckDB)")
    _rendered_output(p, "dir")
    p.add_argument("--workers", type=v.int_at_least(1), default=None, help="reader threads (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_index)

    p = sub.add_parser("view", help="a static site to browse a render/demo/batch output (player, overlays, plan)")
    _rendered_output(p, "dir")
    p.add_argument("--out", type=Path, default=None, help="the site's folder (default DIR/site)")
    p.add_argument("--serve", type=v.port, default=None, metavar="PORT",
                   help="then serve the site over HTTP on this port (0: any free one), e.g. through ssh -L")
    p.add_argument("--host", default="127.0.0.1", help="the address --serve listens on")
    p.add_argument("--width", type=v.int_at_least(16), default=640, help="images wider than this are scaled down")
    p.add_argument("--format", choices=("webp", "png"), default="webp", help="image encoding (png: lossless)")
    p.add_argument("--quality", type=v.int_at_least(1), default=85, help="WebP quality (100: lossless)")
    p.add_argument("--no-readout", action="store_true",
                   help="leave out the hover readout's per-pixel data (about each frame's EXR size)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_view)


def _add_stage_commands(sub):
    """camera, annotate: one stage of the pipeline on its own."""
    p = sub.add_parser("camera", help="plan the adaptive camera (TRUMANS B.7)")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--out", required=True, type=Path, help="folder for camera.json and camera_plan.json")
    p.add_argument("--plot", action="store_true", help="also the plan's plots (θ over time, top-down map, heat map)")
    p.add_argument("--res", type=v.resolution, default=(RenderSettings.width, RenderSettings.height),
                   help=f"WxH of the image the cameras are planned for (default: {RenderSettings.width}x"
                        f"{RenderSettings.height})")
    p.add_argument("--keyframe-interval", type=v.int_at_least(1), default=PlannerConfig.keyframe_interval,
                   help="frames between B.7's keyframes")
    p.add_argument("--proposals", type=v.int_at_least(1), default=PlannerConfig.proposals,
                   help="camera proposals on the ring around the human at each keyframe")
    p.add_argument("--radius", type=v.finite_float(0.0, inclusive=False), default=RenderSettings.camera_radius,
                   help="the ring's radius (m)")
    p.add_argument("--height", type=v.finite_float(0.0, inclusive=False), default=RenderSettings.camera_height,
                   help="the cameras' height above the floor (m)")
    p.add_argument("--variant", type=v.variant, default=RenderSettings.variant, help="Mitsuba variant of its ray casts")
    p.set_defaults(func=cmd_camera)

    p = sub.add_parser("annotate", help="contact, penetration, keypoints, parameters, labels")
    p.add_argument("sequence", type=v.sequence_path, help="manifest, or a folder with one")
    p.add_argument("--out", required=True, type=Path, help="folder for annotations/ (and its plots)")
    p.add_argument("--camera", type=v.existing_path, default=None,
                   help="camera.json for the camera-level files (keypoints, SMPL-X in the camera; default: OUT's)")
    p.add_argument("--distance", type=v.finite_float(0.0, 1.0, inclusive=False), default=0.02,
                   help="contact distance threshold (m)")
    p.add_argument("--angle", type=v.finite_float(0.0, 180.0, inclusive=False), default=60.0,
                   help="contact angle threshold (deg)")
    p.add_argument("--variant", type=v.variant, default=RenderSettings.variant, help="Mitsuba variant of its ray casts")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_annotate)


def _on_stop_signal(signum, frame):
    import signal

    from scenes.io_utils import request_stop

    request_stop(signal.Signals(signum).name)  # acted on between frames (scenes.io_utils.check_stop)


def main(argv=None):
    import errno
    import signal

    from scenes.io_utils import (check_output_folder, remove_active_temporaries, remove_if_holds_no_files,
                                  remove_written_folder)
    from scenes.engines.mitsuba_runtime import BackendError

    args = build_parser().parse_args(joined_values(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    repeats = RepeatedWarnings()
    for handler in logging.getLogger().handlers:
        handler.addFilter(repeats)
    from scenes.io_utils import Stopped

    previous = {sig: signal.signal(sig, _on_stop_signal) for sig in (signal.SIGTERM, signal.SIGINT)} \
        if _main_thread() else {}
    out = getattr(args, "out", None)
    written = Path(args.dir) / SITE_DIR if args.command == "view" and out is None else out  # view's default site
    created = written is not None and not Path(written).exists()  # a folder this command makes, and may remove
    try:
        if out is not None and args.command not in ("check", "preview", "export", "export-coco", "export-rerun"):
            check_output_folder(out)
        status = args.func(args) or 0
        for line in repeats.summary():  # a refusal stays its one line
            print(line, file=sys.stderr)
        return status
    except (InputError, BackendError) as exc:
        print(f"hsi-render: error: {exc}", file=sys.stderr)
        if created:
            (remove_written_folder if args.command in WHOLE_OUTPUT_COMMANDS else remove_if_holds_no_files)(written)
        return EXIT_BAD_INPUT
    except OSError as exc:  # full disk, permissions, a path that is a folder: one line, no traceback
        where = f" ({exc.filename})" if exc.filename else ""
        reason = "no space left on the device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        print(f"hsi-render: error: {reason}{where}; nothing half-written was kept", file=sys.stderr)
        if created:
            (remove_written_folder if args.command in WHOLE_OUTPUT_COMMANDS else remove_if_holds_no_files)(written)
        return EXIT_BAD_INPUT
    except Exception:  # a failure no check foresaw: what this command made goes, then the traceback
        if created and args.command in WHOLE_OUTPUT_COMMANDS:
            remove_written_folder(written)
        raise
    except (Stopped, KeyboardInterrupt) as exc:
        removed = remove_active_temporaries()
        name = exc.signal_name if isinstance(exc, Stopped) else "SIGINT"
        print(f"hsi-render: stopped by {name}; {len(removed)} unfinished file(s) removed, finished frames kept",
              file=sys.stderr)
        return EXIT_SIGTERM if name == "SIGTERM" else EXIT_SIGINT
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for handler in logging.getLogger().handlers:
            handler.removeFilter(repeats)


def _main_thread():
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
