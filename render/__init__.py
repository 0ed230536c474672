"""render: Mitsuba scene, ground-truth passes, writers, CLI and batch rendering.

Public surface: `render.renderer.render_sequence`, `render.renderer.render_preview`,
`render.mitsuba_scene.MitsubaScene`, `render.cli.main`.
"""
