"""scenes: sequence format, loaders, SMPL-X body model and the per-frame world state.

Public surface: `scenes.manifest.load_sequence`, `scenes.assembler.SceneAssembler`,
`scenes.body_model.BodyModel`, `scenes.demo.write_demo_sequence`, `scenes.errors.InputError`.
"""
