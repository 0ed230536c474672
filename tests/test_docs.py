"""The documentation cannot drift (#44): the site builds with --strict (a broken link or reference
fails it), the manifest's JSON Schema file is current, every YAML block of the docs and README
validates against the schema and the loader's model, every shell command parses with the real
command line (the tour's run on the demo at a small size), and the README stays an entrance."""
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = sorted(DOCS.glob("*.md")) + [README]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
SHELLS = ("sh", "bash", "console", "shell")
OTHER_PROGRAMS = {"ray", "rerun", "pip", "ssh", "mkdocs", "python", "duckdb"}  # not ours: not parsed
README_MAX_LINES = 150


def _blocks(kinds):
    """(page, n, text) of every fenced block of those languages in the docs and the README."""
    for page in PAGES:
        for n, m in enumerate(FENCE.finditer(page.read_text(encoding="utf-8"))):
            if m.group(1) in kinds:
                yield pytest.param(page, m.group(2), id=f"{page.relative_to(ROOT)}#{n}")


def _commands(text):
    """The command lines of a shell block: comments dropped, continuations joined, `$ ` cut."""
    text = re.sub(r"\\\n\s*", " ", text)
    for line in text.splitlines():
        line = line.strip().removeprefix("$ ")
        words = shlex.split(line, comments=True)
        if words:
            yield words


def _build(out, config=ROOT / "mkdocs.yml"):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # Material's banner about MkDocs 2.0, not a page's problem
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config),
                           "-d", str(out)], cwd=config.parent, capture_output=True, text=True, timeout=600, env=env)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    done = _build(out)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_the_site_builds_strict_and_offline(site):
    """Every page in the nav is built; the generated pages hold what they are generated from;
    nothing is fetched from a CDN or a font service (the site works with no network)."""
    from scenes.sequence.manifest_schema import SequenceManifest, ViewSpec

    class ConfigLoader(yaml.SafeLoader):  # mkdocs.yml's own tags (!relative) read as plain values
        pass

    ConfigLoader.add_multi_constructor("!", lambda loader, suffix, node: None)
    nav = yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=ConfigLoader)["nav"]
    listed = re.findall(r"[\w-]+\.md", json.dumps(nav))
    assert sorted(listed) == sorted(p.name for p in DOCS.glob("*.md")), "a page left out of the nav (or a stray one)"
    for page in listed:  # the offline plugin writes page.html (file:// has no folder index)
        assert (site / page.replace(".md", ".html")).is_file(), page
    reference = (site / "manifest-reference.html").read_text()
    for field in list(SequenceManifest.model_fields) + list(ViewSpec.model_fields):
        assert f"<code>{field}</code>" in reference, field
    cli = (site / "cli.html").read_text()
    assert "usage: hsi-render schema" in cli and "usage: hsi-render render" in cli
    api = (site / "api.html").read_text()
    assert "open_dataset" in api and "A sequence manifest (YAML or JSON)" in api  # load_sequence's docstring
    html = " ".join(p.read_text(errors="replace") for p in site.rglob("*.html"))
    fetched = re.findall(r"<(?:script|link|img)\b[^>]*\b(?:src|href)=\"((?:https?:)?//[^\"]+)", html)
    assert fetched == [], "a page loads something from the network"
    assert "<script" in html and "assets/iframe-worker" in html  # the check sees the pages' own scripts
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", " ".join(p.read_text() for p in DOCS.glob("*.md"))):
        assert (DOCS / image).is_file(), image


def test_the_strict_build_fails_on_a_broken_link(tmp_path):
    """--strict is what catches drift: one link to a page that is not there fails the build."""
    import shutil

    shutil.copytree(DOCS, tmp_path / "docs", ignore=shutil.ignore_patterns("*.png", "*.jpg"))
    shutil.copy(ROOT / "mkdocs.yml", tmp_path / "mkdocs.yml")
    (tmp_path / "bench").mkdir()
    shutil.copy(ROOT / "bench" / "RESULTS.md", tmp_path / "bench" / "RESULTS.md")
    shutil.copy(README, tmp_path / "README.md")
    for page in (tmp_path / "docs").glob("*.md"):  # the images are left out of the copy: so are their links
        page.write_text(re.sub(r"!\[[^\]]*\]\([^)]+\)", "", page.read_text()))
    config = tmp_path / "mkdocs.yml"
    config.write_text(config.read_text().replace("  - mkdocstrings:", "  - mkdocstrings:\n      enabled: false")
                      .replace("  - offline\n", ""))
    (tmp_path / "docs" / "api.md").write_text("# Python API\n")
    index = tmp_path / "docs" / "index.md"
    index.write_text(index.read_text() + "\nSee [the renamed page](no-such-page.md).\n")
    done = _build(tmp_path / "site", config)
    assert done.returncode != 0 and "no-such-page.md" in done.stderr, done.stderr[-2000:]


def test_the_schema_file_is_current_and_the_command_prints_it(capsys):
    from render.cli.main import main
    from scenes.sequence.manifest_reference import SCHEMA_FILE, schema_text

    committed = (DOCS / SCHEMA_FILE).read_text()
    assert committed == schema_text(), "docs/sequence.schema.json is stale: hsi-render schema > docs/sequence.schema.json"
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == committed


def test_the_schema_underlines_what_the_loader_refuses(demo_manifest):
    """The schema an editor checks and the loader agree: the demo's manifest passes both; a
    misspelt field, a wrong type, a value out of range and an unknown enum fail both."""
    import jsonschema
    from pydantic import ValidationError

    from scenes.sequence.manifest_reference import json_schema
    from scenes.sequence.manifest_schema import SequenceManifest

    validator = jsonschema.Draft202012Validator(json_schema())
    good = yaml.safe_load(demo_manifest.read_text())
    assert list(validator.iter_errors(good)) == []
    SequenceManifest.model_validate(good)
    broken = {"a misspelt field": {**good, "frame": 3},
              "a wrong type": {**good, "frames": "many"},
              "out of range": {**good, "fps": -1},
              "an unknown split": {**good, "split": "holdout"},
              "a misspelt view field": {**good, "views": [{"name": "a", "baseline_m": 0.1}]},
              "a character's unknown fit": {**good, "human": {**good["human"], "character": {"file": "a.glb", "fit": "x"}}}}
    for what, data in broken.items():
        assert list(validator.iter_errors(data)), f"the schema lets {what} through"
        with pytest.raises(ValidationError):
            SequenceManifest.model_validate(data)
    short = {**good, "human": {**good["human"], "character": "Soldier.glb"}}  # the file-only short form
    assert list(validator.iter_errors(short)) == []
    SequenceManifest.model_validate(short)


def _check_classes(node, where):
    from scenes.classes import class_id

    if isinstance(node, dict):
        for key, value in node.items():
            if key == "class":
                class_id(value, file="docs", field=where)
            _check_classes(value, f"{where}.{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            _check_classes(value, f"{where}[{i}]")


@pytest.mark.parametrize("page,text", list(_blocks(("yaml", "yml"))))
def test_every_yaml_block_is_a_valid_manifest_or_part_of_one(page, text):
    """A block with `format:` is a whole manifest; any other is a part of one (its top-level
    keys manifest fields), validated inside a minimal manifest. Both by the JSON Schema and by
    the loader's own model and class table."""
    import jsonschema

    from scenes.sequence.manifest_reference import json_schema
    from scenes.sequence.manifest_schema import SequenceManifest

    data = yaml.safe_load(text)
    assert isinstance(data, dict), "a YAML block must be a mapping"
    whole = data if "format" in data else {"name": "docs_example", "frames": 1, **data}
    errors = [f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
              for e in jsonschema.Draft202012Validator(json_schema()).iter_errors(whole)]
    assert errors == []
    SequenceManifest.model_validate(whole)
    _check_classes(whole, "manifest")


@pytest.fixture()
def parser(monkeypatch):
    """The real command line, with path arguments not checked for existence (a doc's paths are
    placeholders): every option name, choice and value check is the shipped one."""
    from render.cli import values

    for check in ("existing_path", "sequence_path"):
        monkeypatch.setattr(values, check, Path)
    from render.cli.main import build_parser

    return build_parser()


@pytest.mark.parametrize("page,text", list(_blocks(SHELLS)))
def test_every_shell_command_parses(page, text, parser):
    for words in _commands(text):
        program, args = words[0], words[1:]
        if program == "./hsi" and args[:1] == ["test"]:
            continue  # pytest's arguments: .ci/run's own command (checked below)
        if program in ("./hsi", "hsi-render"):
            parser.parse_args(args)
        else:
            assert program in OTHER_PROGRAMS, f"{' '.join(words)}: not a command the docs know"


def test_inline_hsi_render_commands_parse(parser):
    """Commands quoted inline (`hsi-render ...`) in the prose parse too, where they are whole
    (no placeholders in brackets)."""
    checked, broken = 0, []
    for page in PAGES:
        for m in re.finditer(r"`((?:\./hsi|hsi-render) [^`]+)`", page.read_text(encoding="utf-8")):
            line = m.group(1)
            if any(c in line for c in "[]|…<>") or "..." in line:
                continue
            words = shlex.split(line)
            if words[1:2] == ["test"] or len(words) < 3:
                continue  # the suite's command, or a command named, not given
            try:
                parser.parse_args(words[1:])
            except SystemExit:
                broken.append(f"{page.name}: `{line}`")
            checked += 1
    assert broken == [], "these do not parse"
    assert checked >= 8  # the regex still finds the prose's commands


@pytest.mark.parametrize("page,text", list(_blocks(("python",))))
def test_every_python_block_compiles(page, text):
    compile(text, f"{page.name}", "exec")


def test_the_tour_runs_on_the_demo_at_a_small_size(tmp_path, monkeypatch):
    """getting-started's five-minute tour, each command as written plus a small size for the demo,
    then its Python block."""
    from render.cli.main import main

    page = (DOCS / "getting-started.md").read_text()
    tour = page[page.index("## A five-minute tour"):]
    blocks = FENCE.findall(tour)
    shell = next(text for kind, text in blocks if kind == "sh")
    monkeypatch.chdir(tmp_path)
    commands = list(_commands(shell))
    assert [w[1] for w in commands] == ["demo", "view", "export-trumans", "check"]
    for words in commands:
        args = words[1:] + (["--frames", "24", "--res", "32x24", "--spp", "1", "--quiet"] if words[1] == "demo" else [])
        assert main(args) == 0, " ".join(words)
    assert (tmp_path / "demo-out" / "render" / "site" / "index.html").is_file()
    python = next(text for kind, text in blocks if kind == "python")
    scope = {}
    exec(compile(python, "getting-started.md", "exec"), scope)
    assert scope["frame"]["rgb"].shape == (24, 32, 3)


def test_the_readme_is_an_entrance():
    """At most 150 lines; its two commands are the ones .ci/run relies on; every page it links exists."""
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_MAX_LINES
    first = next(t for kind, t in FENCE.findall(text) if kind in SHELLS)
    assert [w[:2] for w in _commands(first)] == [["./hsi", "demo"], ["./hsi", "test"]]
    assert re.search(r"^exec \./hsi test\b", (ROOT / ".ci" / "run").read_text(), re.M)
    for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
        assert (ROOT / target).exists(), target
