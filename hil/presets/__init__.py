"""Rotor specs shipped with the package; ``preset_path(name)`` finds one."""

from importlib import resources


def preset_path(name="ims_testbench"):
    """Path of a shipped preset spec, e.g. 'ims_testbench'."""
    path = resources.files(__name__) / f"{name}.toml"
    if not path.is_file():
        available = sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".toml"))
        raise FileNotFoundError(f"no preset {name!r} (available: {', '.join(available)})")
    return path


def resolve_spec(name):
    """A spec path from a file path, or from a preset name when no such file exists (FileNotFoundError)."""
    from pathlib import Path

    path = Path(name)
    if not path.suffix and not path.exists():
        return preset_path(str(name))
    return path
