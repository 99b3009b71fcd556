"""`kinetext blender-addon -o DIR`: the Blender add-on (kinetext/blender/kinetext_addon) as DIR/kinetext_addon.zip.

Install it in Blender with Edit > Preferences > Add-ons > Install... (the zip), enable "Animation: kinetext: text to
motion", and find the panel in the 3D view's sidebar (N), tab "kinetext". The add-on runs this kinetext executable
(set its path in the add-on's preferences when `kinetext` is not on Blender's PATH). The zip is reproducible: the
same add-on gives the same bytes (fixed time stamps, sorted names).
"""

from __future__ import annotations

import argparse
import io
import shutil
import sys
import zipfile
from pathlib import Path

from kinetext.atomic import atomic_write_bytes, refuse_existing

ADDON = "kinetext_addon"
ZIP_NAME = f"{ADDON}.zip"
ZIP_TIME = (2024, 1, 1, 0, 0, 0)


def addon_folder() -> Path:
    return Path(__file__).resolve().parents[1] / "blender" / ADDON


def addon_zip_bytes() -> bytes:
    """The add-on's files (its .py files, no caches) under ADDON/ in a zip."""
    src = addon_folder()
    files = sorted(p for p in src.rglob("*.py") if "__pycache__" not in p.parts)
    if not files:
        raise FileNotFoundError(f"{src}: the add-on's files are missing from this kinetext install")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for p in files:
            info = zipfile.ZipInfo(f"{ADDON}/{p.relative_to(src).as_posix()}", ZIP_TIME)
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, p.read_bytes())
    return buf.getvalue()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", type=Path, required=True, help=f"folder to write {ZIP_NAME} into")
    p.add_argument("--overwrite", action="store_true", help=f"replace an existing {ZIP_NAME}")


def run(args: argparse.Namespace) -> int:
    out_dir: Path = args.output
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir}: is a file; -o names the folder to write {ZIP_NAME} into")
    target = out_dir / ZIP_NAME
    if not args.overwrite:
        refuse_existing([target])
    atomic_write_bytes(target, addon_zip_bytes(), exclusive=not args.overwrite)
    beside = Path(sys.executable).parent / "kinetext"  # this environment's command (a venv's bin/)
    exe = shutil.which("kinetext") or (str(beside) if beside.is_file() else "the path of the kinetext command")
    print(f"{target}  (Blender: Edit > Preferences > Add-ons > Install..., enable 'kinetext: text to motion')")
    print(f"the add-on runs kinetext from PATH; if Blender's PATH lacks it, set this in its preferences: {exe}")
    return 0
