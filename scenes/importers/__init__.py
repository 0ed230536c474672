"""Reading other people's files: meshes (OBJ/PLY/glTF), URDF, TRUMANS data, numpy-only pickles."""
