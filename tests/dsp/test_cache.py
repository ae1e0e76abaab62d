"""numba's on-disk cache cannot go stale: editing a callee kernel in another file changes the fused result.

The package is copied into a temporary folder and run there in subprocesses: the plant's ``plant_run``
(hil/plant.py) calls ``gaussian_pair`` (hil/noise.py). numba alone keys the cached ``plant_run`` to
hil/plant.py only; dsp.cache keys every cached kernel to all kernel sources.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dsp import cache

ROOT = Path(cache.__file__).resolve().parents[1]
PROBE = """
from hil.plant import Plant, PlantConfig, SpeedProfile
from hil.presets import preset_path
from hil.rotor import load_spec
plant = Plant(PlantConfig(load_spec(preset_path()), speed=SpeedProfile.constant(3000.0), seed=7))
frames = plant.run_constant(5)
print(repr(float(frames[-1, plant.channel("voltage_2H_v")])))
"""
ORIGINAL = "    return radius * np.cos(angle), radius * np.sin(angle)"
EDITED = "    return 3.0 * radius * np.cos(angle), 3.0 * radius * np.sin(angle)"


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("tree")
    for package in cache.PACKAGES:
        shutil.copytree(ROOT / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def probe(root):
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}  # the in-tree cache
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=root,
                          env={**env, "PYTHONPATH": str(root)})
    assert done.returncode == 0, done.stderr[-2000:]
    return float(done.stdout.strip().splitlines()[-1])


def test_editing_a_callee_in_another_file_changes_the_fused_result_on_the_next_run(tree):
    noise = tree / "hil" / "noise.py"
    assert ORIGINAL in noise.read_text()
    before = probe(tree)
    assert probe(tree) == before  # the second run loads the cache: the same noise
    assert list((tree / "hil" / "__pycache__").glob("plant.plant_run-*.nbi"))  # it was cached
    noise.write_text(noise.read_text().replace(ORIGINAL, EDITED))
    # what numba alone would do: stamp the edited sources as if they had been compiled, and the cached
    # plant_run (its own file unchanged) still runs the old noise
    stamp = tree / "dsp" / "__pycache__" / cache.STAMP
    stamp.write_text(cache.sources_digest(tree) + "\n")
    assert probe(tree) == before
    stamp.write_text("the build before the edit\n")  # what the stamp says after the edit: another build
    after = probe(tree)
    assert after != before
    # the voltage noise tripled: the offset plus 3x the same standard normal draw
    assert after - 500.0 == pytest.approx(3.0 * (before - 500.0), rel=1e-9)


def test_a_fresh_cache_is_kept_and_a_stale_one_purged(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(cache, "_mirror_bases", lambda: [])
    for package in cache.PACKAGES:
        (tmp_path / package / "__pycache__").mkdir(parents=True)
    (tmp_path / "dsp" / "k.py").write_text("from numba import njit\n")
    cached = tmp_path / "dsp" / "__pycache__" / "k.f-1.py311.nbi"

    def check():
        cache._fresh.discard(tmp_path)
        return cache.ensure_fresh(tmp_path)

    cached.write_text("index")
    assert check() == 1 and not cached.exists()  # no stamp yet: another build
    cached.write_text("index")
    assert check() == 0 and cached.exists()  # stamped: the sources are the cache's
    (tmp_path / "dsp" / "k.py").write_text("from numba import njit  # edited\n")
    assert check() == 1 and not cached.exists()
    cached.write_text("index")
    (tmp_path / "drivers" / "rings.py").write_text("IN_FRAME = 3\n")  # a constant a kernel compiles in
    assert check() == 1 and not cached.exists()
    assert [p.name for p in cache.kernel_sources(tmp_path)] == ["k.py"]


def test_in_numba_cache_dir_only_this_packages_files_are_purged(tmp_path, monkeypatch):
    base = tmp_path / "numba_cache"
    monkeypatch.setattr(cache, "_mirror_bases", lambda: [base])
    root = tmp_path / "tree"
    (root / "dsp").mkdir(parents=True)
    (root / "dsp" / "k.py").write_text("from numba import njit\n")
    ours = cache._mirrored_dir(base, root / "dsp" / "k.py")
    ours.mkdir(parents=True)
    (ours / "k.f-1.py311.nbi").write_text("index")
    foreign = base / "dsp_0123456789abcdef" / "k.f-1.py311.nbi"  # another project's dsp/k.py
    foreign.parent.mkdir(parents=True)
    foreign.write_text("index")
    cache._fresh.discard(root)
    assert cache.ensure_fresh(root) == 1
    assert not (ours / "k.f-1.py311.nbi").exists() and foreign.exists()
