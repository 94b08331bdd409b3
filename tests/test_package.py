"""omip_py installs with levels/ and models/ mapped into it, editable and as a wheel."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_editable_install_maps_levels_and_models():
    import omip_py.levels.segmentation
    import omip_py.models.se3

    assert Path(omip_py.models.se3.__file__).resolve().parent == ROOT / "models"
    seg_dir = Path(omip_py.levels.segmentation.__file__).resolve().parent
    assert seg_dir == ROOT / "levels" / "segmentation"


def test_wheel_contains_mapped_packages_and_imports(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path / "dist"), str(ROOT)],
        check=True,
    )
    (wheel,) = (tmp_path / "dist").glob("omip_py-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "omip_py/models/se3.py" in names
    assert "omip_py/levels/segmentation/__init__.py" in names
    # no generic top-level packages leak into site-packages
    assert not any(n.startswith(("models/", "levels/")) for n in names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps",
         "--target", str(target), str(wheel)],
        check=True,
    )
    out = subprocess.run(
        [sys.executable, "-I", "-c",
         "import sys; sys.path.insert(0, sys.argv[1]); import omip_py.models, omip_py.levels; "
         "print(omip_py.models.__file__)", str(target)],
        check=True, capture_output=True, text=True,
    )
    assert str(target) in out.stdout
