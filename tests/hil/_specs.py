"""Small rotor specs for analytic tests, built as dicts (the TOML structure)."""

STEEL = {"youngs_modulus_pa": 2.1e11, "density_kg_m3": 7850.0, "poisson": 0.3}
RIGID = 1e13


def uniform_shaft(length_m, diameter_m, elements=20, density=7850.0, supports=True, **extra):
    spec = {
        "rotor": {"name": "uniform"},
        "materials": {"steel": dict(STEEL, density_kg_m3=density)},
        "shaft": [{"length_m": length_m, "outer_diameter_m": diameter_m, "elements": elements}],
    }
    if supports:
        spec["bearings"] = [
            {"name": "left", "node": 0, "kyy": RIGID, "kzz": RIGID},
            {"name": "right", "node": elements, "kyy": RIGID, "kzz": RIGID},
        ]
    spec.update(extra)
    return spec
