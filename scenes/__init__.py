"""scenes: sequence format, loaders, SMPL-X body model and the per-frame world state.

Public surface: `scenes.sequence.manifest.load_sequence`, `scenes.assembler.SceneAssembler`,
`scenes.body.body_model.BodyModel`, `scenes.demo.write_demo_sequence`, `scenes.errors.InputError`.
"""
