"""Reading other people's files: meshes (OBJ/PLY/glTF), URDF, numpy-only pickles."""
