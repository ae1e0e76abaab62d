"""The compiled kernels' cache: where numba keeps them, whether they are compiled for this CPU, warming it.

A loop whose kernel is not in the cache compiles it at start (10-30 s on a
2-core PC, the GIL held), so a rig PC warms the cache once at install
(``rt-doctor --warm``) and again after an upgrade. numba keeps a kernel's
machine code per CPU model and features: a cache copied from another machine
is cold here. An upgrade, or any edit of the package's sources, empties the
cache (dsp.cache: numba alone would not notice a callee changed in another
file), so warm it after each.
"""

import importlib
import os
import tempfile
import time
import uuid

from rt.doctor.report import OK, WARN, Finding

# (module, function, what needs it)
KERNELS = (("rt.loop", "run_loop", "--driver sim"),
           ("rt.loop", "run_link_loop", "--driver can, serial, replay"),
           ("rt.shm_loop", "run_shm_loop", "--driver shm"),
           ("drivers.shm_daq", "run_shm_daq", "rt-fake-daq --link shm"),
           ("rt.bench", "stall_floor", "rt-bench, rt-doctor's stall floor"))
WARM_FIX = "rt-doctor --warm (compiles every kernel into the cache: about a minute, once per install or upgrade)"


def kernel_state(dispatcher):
    """(cache folder, compiled for this CPU?) of a ``numba.njit(cache=True)`` function; reads numba's index
    of the function (its file's stamp checked by numba), keys of which carry the CPU they were compiled for."""
    from numba.core.registry import cpu_target

    cache = dispatcher._cache
    here = cpu_target.target_context.codegen().magic_tuple()
    try:
        index = cache._cache_file._load_index()
    except (OSError, EOFError, ValueError):
        index = {}
    return cache._cache_path, any(key[1] == here for key in index)


def compiled_cache(host, cpu):
    """One finding for the kernels the loop and the tools run."""
    states, cold, folders = {}, [], set()
    for module, name, needed_by in KERNELS:
        try:
            dispatcher = getattr(importlib.import_module(module), name)
            folder, warm = kernel_state(dispatcher)
        except Exception as error:  # an import that fails here would fail in rt-loop: say which  # noqa: BLE001
            return Finding("compiled_cache", WARN, f"cannot inspect {module}.{name}: {type(error).__name__}: "
                           f"{error}", "reinstall the package (pip install -e .)")
        states[f"{module}.{name}"] = {"folder": folder, "warm": warm, "needed_by": needed_by}
        folders.add(folder)
        if not warm:
            cold.append(f"{name} ({needed_by})")
    unwritable = sorted(f for f in folders if not os.access(f if os.path.isdir(f) else os.path.dirname(f), os.W_OK))
    where = ", ".join(sorted(folders))
    data = {"kernels": states, "unwritable": unwritable}
    if cold:
        note = f"; not writable by this user: {', '.join(unwritable)}" if unwritable else ""
        return Finding("compiled_cache", WARN, f"{len(cold)} of {len(KERNELS)} kernels not compiled for this CPU: "
                       f"{', '.join(cold)} (each compiles at its first start, 10-30 s){note}", WARM_FIX, data)
    return Finding("compiled_cache", OK, f"all {len(KERNELS)} kernels compiled for this CPU, in {where}", data=data)


def warm(progress=print):
    """Compile every kernel of :data:`KERNELS` by running each briefly: a sim run recorded, its replay, the
    loop over shared memory against the fake DAQ in lockstep, the stall floor. Writes only a temporary
    folder and a segment under /dev/shm, both removed. Returns the seconds it took."""
    from drivers.shm_daq import ShmDaq
    from hil.config import RigConfig
    from hil.rig import model_rotor, plant_config
    from rt import bench
    from rt.build import build
    from rt.runner import run_against_daq
    from rt.session import run

    started = time.monotonic()
    fast = RigConfig().replace("loop", pace="fast", duration_s=0.05)
    with tempfile.TemporaryDirectory(prefix="rt-doctor-warm-") as folder:
        recording = os.path.join(folder, "warm.h5")
        progress("warming: the sim loop (--driver sim) ...")
        run(fast, record=recording)
        progress("warming: the link loop (--driver can, serial, replay) ...")
        run(fast.replace("driver", name="replay", recording=recording, replay_pace="fast"))
    progress("warming: the shared-memory loop and the fake DAQ's clock (--driver shm) ...")
    path = f"/dev/shm/rotorsense-warm-{uuid.uuid4().hex[:12]}"
    shm = fast.replace("driver", name="shm", shm_path=path)
    daq = ShmDaq(plant_config(shm.replace("driver", name="sim"), model_rotor(shm)), path=path, pace="lockstep",
                 offset_v=shm.safety.offset_v, slew_v_per_s=shm.safety.slew_v_per_s)
    try:
        setup = build(shm)
    except BaseException:
        daq.close()
        raise
    run_against_daq(setup, daq)
    progress("warming: the stall floor (rt-bench, rt-doctor) ...")
    bench.measure_stall_floor(0.01, 100_000, 60_000)
    return time.monotonic() - started
