"""Offline, project-local settings for ultralytics and ONNX Runtime; import before either.

ultralytics otherwise resolves DNS at import, writes settings to the home folder, tries
to pip-install missing extras and to download Arial.ttf for plotting; onnxruntime sends
telemetry unless told not to. Importing this module sets, unless already set:

- ``YOLO_OFFLINE=1``, ``YOLO_AUTOINSTALL=0``, ``ORT_DISABLE_TELEMETRY=1``;
- ``YOLO_CONFIG_DIR`` and ``MPLCONFIGDIR`` under ``<project>/.cache`` (git-ignored), or
  ``$XDG_CACHE_HOME``/``~/.cache`` when the package is installed elsewhere;
- a local ``Arial.ttf`` in ``$YOLO_CONFIG_DIR/Ultralytics/`` (a copy of matplotlib's
  DejaVuSans.ttf), so nothing is downloaded.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path


def _cache_root() -> Path:
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / ".git").exists() and (parent / "src").is_dir():
            return parent / ".cache"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sar_yolo_detector"


CACHE = _cache_root()


def setup() -> Path:
    """Apply the settings (idempotent); returns the ultralytics config dir."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "0")
    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    os.environ.setdefault("YOLO_VERBOSE", "False")
    cfg = Path(os.environ.setdefault("YOLO_CONFIG_DIR", str(CACHE / "ultralytics")))
    os.environ.setdefault("MPLCONFIGDIR", str(CACHE / "matplotlib"))
    font_dir = cfg / "Ultralytics"
    font_dir.mkdir(parents=True, exist_ok=True)
    Path(os.environ["MPLCONFIGDIR"]).mkdir(parents=True, exist_ok=True)
    font = font_dir / "Arial.ttf"
    if not font.exists():
        try:
            import matplotlib

            src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
            shutil.copyfile(src, font)
        except (ImportError, OSError):
            pass  # plotting falls back; detection does not need the font
    return cfg


def use_threads(n: int | None = None) -> int:
    """Let ultralytics/torch use ``n`` CPU threads (default: all cores); returns the count."""
    n = int(n or os.cpu_count() or 1)
    try:
        import torch

        torch.set_num_threads(n)
        from ultralytics.utils import torch_utils

        torch_utils.NUM_THREADS = n
    except ImportError:
        pass
    return n


setup()
