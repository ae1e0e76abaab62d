"""The kernel convention of DESIGN.md section 3, checked on every compiled function in dsp/, hil/ and diag/."""

import dataclasses
import importlib
import pkgutil

import pytest
from numba.core.registry import CPUDispatcher

import diag
import dsp
import hil

MODULES = [
    importlib.import_module(f"{package.__name__}.{info.name}")
    for package in (dsp, hil, diag)
    for info in pkgutil.iter_modules(package.__path__)
    if info.name not in ("cli",)
]
KERNELS = sorted(
    {
        (module.__name__, name): obj
        for module in MODULES
        for name, obj in vars(module).items()
        if isinstance(obj, CPUDispatcher) and obj.__module__ == module.__name__
    }.items()
)


def test_every_dsp_module_was_found():
    names = {module.__name__ for module in MODULES}
    assert {"dsp.fir", "dsp.iir", "dsp.ppf", "dsp.hysteresis", "dsp.selfsense", "dsp.fxlms"} <= names
    assert {"hil.plant", "hil.noise"} <= names
    assert len(KERNELS) >= 18


@pytest.mark.parametrize("key, kernel", KERNELS, ids=[f"{m}.{n}" for (m, n), _ in KERNELS])
def test_kernel_is_nogil_cached_and_never_fastmath(key, kernel):  # noqa: D103
    options = kernel.targetoptions
    assert not options.get("fastmath"), f"{key} is compiled with fastmath: it deletes NaN checks"
    assert options.get("nogil") is True, f"{key} must release the GIL"
    assert kernel._cache.__class__.__name__ != "NullCache", f"{key} must use cache=True"


def test_parameter_classes_are_frozen():
    classes = [
        obj
        for module in MODULES
        for obj in vars(module).values()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module.__name__
    ]
    assert len(classes) >= 8
    for cls in classes:
        assert cls.__dataclass_params__.frozen, f"{cls.__name__} must be a frozen dataclass"
