"""hsi-render's command line: main.py (argument parsing -> stage calls), values.py (parse-time checks)."""
from .main import build_parser, main, settings_from_args

__all__ = ["build_parser", "main", "settings_from_args"]
