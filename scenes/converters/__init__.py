"""Other datasets' releases -> hsi-render sequences (manifest + motion + pose tracks). They sit
above sequence/ and body/, whose formats they write."""
