"""The shipped scenario files (data only; imports nothing).

A scenario file describes one run: what the controllers are asked to do (trajectory,
initial state, gains; parsed by `vdc_core.run_config`) and the true robot the plant
simulates (payload, mismatch, floor, noise, disturbances; parsed by
`plant_sim.scenario`). See docs/plant.md for every key.
"""

from __future__ import annotations

from pathlib import Path

SCENARIO_DIR = Path(__file__).parent
DEFAULT_SCENARIO = SCENARIO_DIR / "realistic.toml"  # the default for experiments


def names() -> list[str]:
    """Names of the shipped scenarios (file stems)."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str | Path | None) -> Path:
    """A shipped scenario by name (``payload``) or any file path; None or "default": the
    default (``realistic``).

    Raises:
        FileNotFoundError: neither a file nor a shipped name (lists the shipped ones).
    """
    if name_or_path is None or name_or_path == "default":
        return DEFAULT_SCENARIO
    p = Path(name_or_path)
    if p.is_file():
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"scenario {str(name_or_path)!r}: no such file, and not a shipped scenario "
                            f"({', '.join(names())})")
