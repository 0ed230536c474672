"""MkDocs hook: the pages that are generated, not written — the manifest reference from the
schema the loader validates with, the command-line reference from the parser — filled in at
build time, so neither can drift from the code."""
import re

MARKER = re.compile(r"<!-- generated: ([a-z-]+) -->")


def _cli_reference():
    import os

    from render.cli.main import build_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal's width: the page's is fixed
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices  # argparse's subparsers
    lines = []
    for name, sub in commands.items():
        lines += [f"## `{name}`", "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def _manifest_reference():
    from scenes.sequence.manifest_reference import markdown_reference

    return markdown_reference().split("\n", 1)[1]  # the page keeps its own title


GENERATORS = {"cli-reference": _cli_reference, "manifest-reference": _manifest_reference}


def on_page_markdown(markdown, page, config, files):
    return MARKER.sub(lambda m: GENERATORS[m.group(1)](), markdown)
