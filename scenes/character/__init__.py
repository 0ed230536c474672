"""Rigged characters (glTF 2.0 / GLB skins) driven by the SMPL-X motion: the file's skin
(gltf_skin.py), which of its bones is which SMPL-X joint (bone_maps.py), the motion carried over
onto its bones with the rest poses reconciled and the skeleton fitted (retarget.py), and the
skinned mesh (skinning.py)."""
