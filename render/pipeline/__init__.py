"""Orchestration: settings, cameras and views, one frame in memory (frame.py), one sequence
(sequence.py: one prepare step for render, views and batch), and whole datasets (batch.py)."""
