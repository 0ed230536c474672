"""A clone with no ../shared beside it (what every user has) passes the suite: every test module
that reads a real fixture is run here in a subprocess with HSI_FIXTURES pointed at an empty
folder, and each of its tests must pass or skip naming the missing fixture; none may fail or error.
Tests marked `no_fixtures` read none and are left to the main run."""
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _fixture_modules():
    return sorted(p for p in (ROOT / "tests").glob("test_*.py") if re.search(r"\bFIXTURES\b", p.read_text()))


def test_the_fixture_modules_skip_not_fail_without_the_fixtures(tmp_path):
    modules = _fixture_modules()
    assert {"test_character.py", "test_fixtures.py", "test_untrusted_files.py"} <= {m.name for m in modules}
    empty = tmp_path / "no_fixtures"
    empty.mkdir()
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("PYTEST_")}
    env["HSI_FIXTURES"] = str(empty)
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not no_fixtures",
                          "-rs", *map(str, modules)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    tail = run.stdout[-3000:] + run.stderr[-2000:]
    summary = run.stdout.strip().splitlines()[-1]
    assert run.returncode == 0, tail
    assert "failed" not in summary and "error" not in summary, tail
    skipped = int(re.search(r"(\d+) skipped", summary).group(1))
    assert skipped >= 60, tail  # the fixture tests are there, and skipped
    reasons = [line for line in run.stdout.splitlines() if line.startswith("SKIPPED")]
    assert reasons and all(str(empty) in line or "fixture" in line for line in reasons), "\n".join(reasons[:20])
