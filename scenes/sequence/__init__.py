"""The sequence format: manifest schema, loading and validation, pose tracks, motion files."""
