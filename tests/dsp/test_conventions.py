"""The kernel convention of docs/dsp.md, checked on every compiled function of every package:
dsp/, hil/, diag/ (diag/ident/ too), drivers/ and rt/."""

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
import textwrap

import pytest
from numba.core.registry import CPUDispatcher

import diag
import drivers
import dsp
import hil
import rt

MODULES = [
    importlib.import_module(info.name)
    for package in (dsp, hil, diag, drivers, rt)
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}.")
]
ALLOCATION = re.compile(r"\bnp\.(empty|zeros|ones|full|array|concatenate|stack|copy)\b|\.copy\(")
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
    assert {"hil.plant", "hil.noise", "rt.loop", "dsp.safety", "dsp.clock", "diag.robust"} <= names
    assert len(KERNELS) >= 30


@pytest.mark.parametrize("key, kernel", KERNELS, ids=[f"{m}.{n}" for (m, n), _ in KERNELS])
def test_kernel_is_nogil_cached_and_never_fastmath(key, kernel):  # noqa: D103
    options = kernel.targetoptions
    assert not options.get("fastmath"), f"{key} is compiled with fastmath: it deletes NaN checks"
    assert options.get("nogil") is True, f"{key} must release the GIL"
    assert kernel._cache.__class__.__name__ != "NullCache", f"{key} must use cache=True"


def test_parameter_classes_are_frozen():
    """Parameter and result classes of the kernels, the physics and the estimators (the loop's and the drivers'
    run-time records, such as counters, are not parameters)."""
    classes = [
        obj
        for module in MODULES
        if module.__name__.split(".")[0] in ("dsp", "hil", "diag")
        for obj in vars(module).values()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module.__name__
    ]
    assert len(classes) >= 8
    for cls in classes:
        assert cls.__dataclass_params__.frozen, f"{cls.__name__} must be a frozen dataclass"


# the per-sample steps, the fused tick's per-sample function and the plant step's callees
PER_TICK = {"process_sample", "bank_run", "_inputs", "_acceleration", "_damping_at", "_speed", "_read_slots", "accumulate",
            "take_output", "electrical_charge_of"}
STEP_KERNELS = [(key, kernel) for key, kernel in KERNELS if "_step" in key[1] or key[1] in PER_TICK]


@pytest.mark.parametrize("key, kernel", STEP_KERNELS, ids=[f"{m}.{n}" for (m, n), _ in STEP_KERNELS])
def test_a_per_sample_step_allocates_nothing(key, kernel):
    """A ``*_step`` kernel runs every tick: its scratch comes with its state, allocated once per run."""
    source = inspect.getsource(kernel.py_func)
    body = source.split('"""')[-1] if source.count('"""') >= 2 else source  # past the docstring
    found = ALLOCATION.search(body)
    assert found is None, f"{key} allocates per call: {found.group(0)}"


def test_the_step_kernels_were_found():
    names = {name for (_, name), _ in STEP_KERNELS}
    assert {"plant_step", "plant_step_arrays", "fxlms_step", "bank_step", "safety_step", "process_sample", "_inputs",
            "_acceleration", "_damping_at", "accumulate", "take_output", "electrical_charge_of"} <= names
    assert ("dsp.selfsense", "bank_run") in {key for key, _ in STEP_KERNELS}  # the loop's per-tick chain call


def _is_borrow(node):
    called = getattr(node, "func", None)
    return isinstance(node, ast.Call) and "borrowed" in (getattr(called, "id", None), getattr(called, "attr", None))


def _borrowing(kernel):
    """What a kernel's source borrows: (parameters, [(line, names borrowed)], names bound to borrowed views,
    {name: lines it is assigned on}, names returned)."""
    function = ast.parse(textwrap.dedent(inspect.getsource(kernel.py_func))).body[0]
    parameters = {a.arg for a in function.args.args}
    borrows, views, assigned, returned = [], set(), {}, set()
    # a borrow's line is its statement's first line (the names it rebinds are assigned there)
    statement_line = {id(node.value): node.lineno for node in ast.walk(function) if isinstance(node, ast.Assign)}
    for node in ast.walk(function):
        if _is_borrow(node):
            argument = node.args[0]
            members = argument.elts if isinstance(argument, ast.Tuple) else [argument]
            borrows.append((statement_line.get(id(node), node.lineno),
                            [m.id if isinstance(m, ast.Name) else ast.unparse(m) for m in members]))
        if isinstance(node, ast.Assign) and _is_borrow(node.value):
            views |= {n.id for target in node.targets for n in ast.walk(target) if isinstance(n, ast.Name)}
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            assigned.setdefault(node.id, []).append(node.lineno)
        if isinstance(node, ast.Return) and node.value is not None:
            returned |= {n.id for n in ast.walk(node.value) if isinstance(n, ast.Name)}
    return parameters, borrows, views, assigned, returned


def _borrowing_violations(source):
    """What breaks dsp.borrow's rule in ``source`` (anything with a ``py_func``), one line each.

    A name borrowed must be a parameter not rebound before the borrow; no name borrowed or bound to
    a borrowed view may be returned. What this reading of the source does not follow: a parameter
    rebound after its borrow and borrowed again in a loop, and a view derived from a borrowed one
    (``row = view[0]``) and returned; nothing in the loops does either.
    """
    parameters, borrows, views, assigned, returned = _borrowing(source)
    found = []
    for line, members in borrows:
        strangers = [m for m in members if m not in parameters]
        if strangers:
            found.append(f"borrows {strangers}, which are not its parameters")
        rebound = [m for m in members if any(at < line for at in assigned.get(m, []))]
        if rebound:
            found.append(f"borrows {rebound} after binding them to something else than its parameters")
    leaving = returned & (views | {m for _, members in borrows for m in members})
    if leaving:
        found.append(f"returns a borrowed array: {sorted(leaving)}")
    return found


BORROWING = [(key, kernel) for key, kernel in KERNELS if "borrowed(" in inspect.getsource(kernel.py_func)]


def test_the_loops_borrow_their_arrays():
    names = {name for (_, name), _ in BORROWING}
    assert {"_sim_loop", "_link_loop", "_shm_loop", "plant_run"} <= names


@pytest.mark.parametrize("key, kernel", BORROWING, ids=[f"{m}.{n}" for (m, n), _ in BORROWING])
def test_a_kernel_borrows_only_its_own_parameters_and_returns_none_of_them(key, kernel):
    """dsp.borrow's rule: what a function borrows, its caller owns until it returns; a local array would be freed
    after its last use, which the borrowing is; a borrowed array returned would outlive its owner."""
    assert _borrowing_violations(kernel) == [], key


def test_the_borrowing_check_finds_a_local_a_rebound_parameter_and_a_returned_view():
    class Source:  # what the check reads of a kernel: its Python function
        def __init__(self, function):
            self.py_func = function

    def borrows_a_local(values):
        scratch = values.copy()
        scratch = borrowed(scratch)
        return values

    def rebinds_then_borrows(values, other):
        values = other
        values, other = borrowed((values, other))

    def returns_a_view(values):
        view = borrowed(values)
        return view

    assert _borrowing_violations(Source(borrows_a_local)) == [
        "borrows ['scratch'], which are not its parameters",
        "borrows ['scratch'] after binding them to something else than its parameters"]
    assert _borrowing_violations(Source(rebinds_then_borrows)) == [
        "borrows ['values'] after binding them to something else than its parameters"]
    assert _borrowing_violations(Source(returns_a_view)) == ["returns a borrowed array: ['view']"]
