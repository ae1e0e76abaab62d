"""numba's on-disk cache kept in step with every kernel's source, callees in other files included.

numba keys a cached function to its own file's time stamp and size: edit a
kernel that another file's fused loop calls (``hil/noise.py`` under
``hil/plant.py``, ``dsp/selfsense.py`` under ``rt/loop.py``) and the loop's
cache still holds the old callee, compiled in. :func:`ensure_fresh` keys the
whole cache to a SHA-256 over the sources of every module that compiles
kernels; when the sources differ from the stamp of the cached build, every
cached kernel of the package is deleted, so the next call compiles afresh.

It runs once per process, when any package with kernels is imported (the
``__init__`` of dsp, hil, diag and rt call it), before a kernel can run. It
covers the in-tree caches (``__pycache__`` beside the sources, numba's
default) and ``NUMBA_CACHE_DIR`` when that is set; it never fails an import
(a cache it cannot clean is left to numba, with a warning).
"""

import hashlib
import os
import warnings
from pathlib import Path

PACKAGES = ("dsp", "hil", "diag", "rt", "drivers")
STAMP = "rotorsense-kernel-sources.sha256"
ROOT = Path(__file__).resolve().parents[1]
_fresh = set()  # roots already checked in this process


def kernel_sources(root=ROOT):
    """The source files (sorted) of every module of the packages that compiles numba kernels."""
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            if "njit" in path.read_text(errors="replace"):
                found.append(path)
    return found


def sources_digest(root=ROOT):
    """SHA-256 over the kernel sources' relative paths and contents."""
    digest = hashlib.sha256()
    for path in kernel_sources(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cache_locations(root):
    """(stamp file, cached-kernel files) per cache location: in-tree and NUMBA_CACHE_DIR."""
    in_tree = [p for package in PACKAGES for p in (root / package).rglob("__pycache__/*.nb[ic]")]
    locations = [(root / "dsp" / "__pycache__" / STAMP, in_tree)]
    configured = os.environ.get("NUMBA_CACHE_DIR")
    if configured:
        base = Path(configured)
        mirrored = [p for p in base.rglob("*.nb[ic]")
                    if any(part in PACKAGES for part in p.relative_to(base).parts)]
        locations.append((base / STAMP, mirrored))
    return locations


def ensure_fresh(root=ROOT):
    """Purge the package's cached kernels if they were compiled from other sources; returns files deleted."""
    root = Path(root)
    if root in _fresh:
        return 0
    _fresh.add(root)
    digest = sources_digest(root)
    deleted = 0
    for stamp, cached in _cache_locations(root):
        try:
            if stamp.is_file() and stamp.read_text().strip() == digest:
                continue
            for path in cached:
                path.unlink(missing_ok=True)
                deleted += 1
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest + "\n")
        except OSError as error:
            warnings.warn(f"rotorsense: cannot keep numba's cache at {stamp.parent} in step with the sources "
                          f"({error.strerror}); kernels edited since may run stale", RuntimeWarning, stacklevel=2)
    return deleted
