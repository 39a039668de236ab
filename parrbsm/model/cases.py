"""Shipped cases: the TOML files of the repository's cases/ folder, installed as package data
(parrbsm.cases), found by name from any folder."""

from importlib import resources
from pathlib import Path

from ..errors import CaseError


def shipped_cases():
    """{name: path} of the shipped cases."""
    root = resources.files("parrbsm.cases")
    return {Path(f.name).stem: Path(str(f)) for f in root.iterdir() if f.name.endswith(".toml")}


def find_case(name):
    """A path as given, or a shipped case by name (cases/NAME.toml)."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    shipped = shipped_cases()
    if name in shipped:
        return shipped[name]
    raise CaseError(name, None, f"is neither a case file nor a shipped case; shipped: {', '.join(sorted(shipped))}")
