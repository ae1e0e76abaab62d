"""numba's on-disk cache kept in step with the package's sources, callees and constants in other files included.

numba keys a cached function to its own file: edit a kernel that another
file's fused loop calls (``hil/noise.py`` under ``hil/plant.py``,
``dsp/selfsense.py`` under ``rt/loop.py``), or a module-level constant it
compiles in (``drivers/rings.py``'s ring layout in ``rt/loop.py``), and the
loop's cache still holds the old one. :func:`ensure_fresh` keys the whole
cache to a SHA-256 over every source file of the five packages; when the
sources differ from the stamp of the cached build, every cached kernel of
the package's source files is deleted, so the next call compiles afresh
(about a minute on a 2-core machine; editing any module of the package costs
that, and never a stale result).

It runs once per process, when any package with kernels is imported (the
``__init__`` of dsp, hil, diag and rt import dsp), before a kernel can run.
It looks where numba caches a file: ``__pycache__`` beside it, the
``NUMBA_CACHE_DIR`` mirror when that is set, and numba's user-wide cache
(a read-only install), deleting only the cache files of this package's
source files. It never fails an import: a cache it cannot clean is left to
numba, with a warning.
"""

import hashlib
import os
import warnings
from pathlib import Path

PACKAGES = ("dsp", "hil", "diag", "rt", "drivers")
STAMP = "rotorsense-kernel-sources.sha256"
ROOT = Path(__file__).resolve().parents[1]
_fresh = set()  # roots already checked in this process


def package_sources(root=ROOT):
    """Every source file (sorted) of the five packages under ``root``."""
    return [path for package in PACKAGES for path in sorted((root / package).rglob("*.py"))]


def kernel_sources(root=ROOT):
    """The source files (sorted) that compile numba kernels (their caches are what gets purged)."""
    return [path for path in package_sources(root) if "njit" in path.read_text(errors="replace")]


def sources_digest(root=ROOT):
    """SHA-256 over the package sources' relative paths and contents."""
    digest = hashlib.sha256()
    for path in package_sources(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _mirror_bases():
    """numba's cache directories outside the tree: NUMBA_CACHE_DIR (if set) and the user-wide one."""
    bases = []
    configured = os.environ.get("NUMBA_CACHE_DIR")
    if configured:
        bases.append(Path(configured))
    try:
        from numba.misc.appdirs import AppDirs
    except ImportError:  # a numba without it: the in-tree and NUMBA_CACHE_DIR caches are still kept fresh
        return bases
    bases.append(Path(AppDirs(appname="numba", appauthor=False).user_cache_dir))
    return bases


def _mirrored_dir(base, source):
    """Where numba caches ``source`` under ``base`` (its _CacheLocator.get_suitable_cache_subpath)."""
    folder = os.path.dirname(os.path.abspath(source))
    return base / f"{os.path.split(folder)[-1]}_{hashlib.sha1(folder.encode()).hexdigest()}"


def _locations(root):
    """(stamp file, cached-kernel files, make the stamp's folder) per cache location: in-tree, then each
    mirror base (stamped only once numba has made it)."""
    sources = kernel_sources(root)

    def cached(folder, source):
        return list(folder.glob(f"{source.stem}.*.nb[ic]")) if folder.is_dir() else []

    in_tree = [p for source in sources for p in cached(source.parent / "__pycache__", source)]
    locations = [(root / "dsp" / "__pycache__" / STAMP, in_tree, True)]
    tag = hashlib.sha1(str(root).encode()).hexdigest()[:16]  # one stamp per checkout sharing a cache dir
    for base in _mirror_bases():
        files = [p for source in sources for p in cached(_mirrored_dir(base, source), source)]
        locations.append((base / f"rotorsense-{tag}-{STAMP}", files, False))
    return locations


def ensure_fresh(root=ROOT):
    """Purge the package's cached kernels that were compiled from other sources; returns files deleted."""
    root = Path(root)
    if root in _fresh:
        return 0
    _fresh.add(root)
    digest = sources_digest(root)
    deleted = 0
    for stamp, cached, make in _locations(root):
        try:
            if stamp.is_file() and stamp.read_text().strip() == digest:
                continue
            for path in cached:
                path.unlink(missing_ok=True)
                deleted += 1
            if make:
                stamp.parent.mkdir(parents=True, exist_ok=True)
            if stamp.parent.is_dir():  # a location numba has not made yet holds nothing to keep fresh
                stamp.write_text(digest + "\n")
        except OSError as error:
            if cached:  # a stale build we cannot remove: say so; a location with nothing cached needs no stamp
                warnings.warn(f"rotorsense: cannot keep numba's cache at {stamp.parent} in step with the sources "
                              f"({error.strerror}); kernels edited since may run stale", RuntimeWarning,
                              stacklevel=2)
    return deleted
