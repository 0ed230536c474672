"""The built wheel, not the source tree: build it, install it alone into a fresh venv, and run a
subcommand of every package from a folder outside the checkout. (A wheel once lacked
annotate.augment because pyproject listed packages by hand.)

The fresh venv borrows the already-installed dependencies through a path entry, so the test
needs no network and checks exactly what it must: that the wheel holds every package."""
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, **kwargs):
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kwargs)
    assert result.returncode == 0, f"{cmd}\n{result.stdout[-2000:]}\n{result.stderr[-4000:]}"
    return result


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    import shutil

    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"  # a copy: building in place leaves build/ and *.egg-info in the checkout
    # what a commit would hold: tracked files and new ones git does not ignore
    tracked = _run(["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard"]).stdout.split()
    for name in tracked:
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "dist"),
          str(source)])
    wheel = next((tmp / "dist").glob("hsi_render-*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    site = Path(sysconfig.get_paths(vars={"base": str(venv), "platbase": str(venv)})["purelib"])
    # Dependencies from the project's environment: a plain path line does not run that folder's
    # .pth files, so the source tree's editable install stays out.
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--no-deps",
          "--no-index", "-q", str(wheel)])
    return wheel, venv


def test_wheel_holds_every_package_of_the_tree(wheel_venv):
    wheel, _ = wheel_venv
    names = zipfile.ZipFile(wheel).namelist()
    packages = {str(p.parent.relative_to(ROOT)).replace(os.sep, ".")
                for top in ("scenes", "camera", "render", "annotate") for p in (ROOT / top).rglob("__init__.py")}
    in_wheel = {n.rsplit("/", 1)[0].replace("/", ".") for n in names if n.endswith("__init__.py")}
    assert packages and packages <= in_wheel, packages - in_wheel
    static = {str(p.relative_to(ROOT)).replace(os.sep, "/") for p in (ROOT / "render" / "view" / "static").iterdir()}
    assert static and static <= set(names), static - set(names)  # the viewer's pages ship with it


def test_a_subcommand_of_each_package_runs_from_the_wheel(wheel_venv, tmp_path):
    _, venv = wheel_venv
    exe = str(venv / "bin" / "hsi-render")
    env = {**os.environ, "PYTHONPATH": ""}
    where = _run([str(venv / "bin" / "python"), "-c", "import annotate.augment, render; print(render.__file__)"],
                 cwd=tmp_path, env=env).stdout
    assert str(ROOT) not in where  # the installed copy, not the checkout
    small = ["--res", "32x24", "--spp", "1", "--quiet"]
    # scenes (demo sequence, export) + render + camera + annotate: the demo runs them all
    _run([exe, "demo", "--out", str(tmp_path / "demo"), "--frames", "6", *small], cwd=tmp_path, env=env)
    sequence = tmp_path / "demo" / "sequence" / "sequence.yaml"
    _run([exe, "export", str(sequence), "--frame", "0", "--out", str(tmp_path / "f.glb")], cwd=tmp_path, env=env)
    _run([exe, "camera", str(sequence), "--out", str(tmp_path / "cam"), "--res", "32x24"], cwd=tmp_path, env=env)
    _run([exe, "annotate", str(sequence), "--out", str(tmp_path / "cam"), "--quiet"], cwd=tmp_path, env=env)
    _run([exe, "augment", str(sequence), "--object", "bottle", "--scale", "1.1", "--out", str(tmp_path / "aug")],
         cwd=tmp_path, env=env)
    _run([exe, "check", str(tmp_path / "demo" / "render")], cwd=tmp_path, env=env)
    assert (tmp_path / "cam" / "labels.json").is_file() and (tmp_path / "aug" / "augment_report.json").is_file()
