"""Load a scenario from a TOML file or a built-in name, with one-line errors naming the key."""

import tomllib
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from orbcal.errors import ScenarioError
from orbcal.scenario.schema import Scenario

__all__ = ["load_scenario", "builtin_names", "scenario_from_dict"]


def builtin_names():
    """Names of the built-in scenarios (``paper``, ``fog``, ...)."""
    d = resources.files("orbcal.scenario") / "builtin"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def _format(err: ValidationError, source: str) -> str:
    e = err.errors()[0]
    key = ".".join(str(x) for x in e["loc"]) or "(top level)"
    msg = e["msg"]
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    inp = e.get("input")
    got = "" if e["type"] in ("extra_forbidden", "missing") else f", got {inp!r}"[:80]
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"{source}: key {key}: {msg}{got}{more}"


def scenario_from_dict(data: dict, source: str = "scenario") -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format(err, source)) from None


def load_scenario(name_or_path) -> Scenario:
    """A :class:`Scenario` from a path to a ``.toml`` file or a built-in name."""
    s = str(name_or_path)
    p = Path(s)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError(f"{s}: no such scenario file")
        try:
            text = p.read_bytes()
        except OSError as err:  # a folder, no permission
            raise ScenarioError(f"{s}: cannot read the scenario file ({err.strerror or err})") from None
        source = p.name
    elif s in builtin_names():
        text = (resources.files("orbcal.scenario") / "builtin" / f"{s}.toml").read_bytes()
        source = f"built-in scenario {s}"
    else:
        raise ScenarioError(f"{s}: neither a .toml file nor a built-in scenario ({', '.join(builtin_names())})")
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{source}: not valid TOML: {err}") from None
    return scenario_from_dict(data, source)
