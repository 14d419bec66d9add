"""The teleoperation sections of a scenario file (TOML), validated once.

Issue 6's scenario schema will absorb these sections; until then ``shared-control analyze`` reads
a file made of them alone. Sections and keys (SI units, the unit in the key's name)::

    [master]       preset = "interact" | "sigma7" | "omega6" (optional: fills the keys below)
                   mass_kg, damping_Ns_per_m, tick_s (default 0.001)
    [hand]         stiffness_N_per_m, damping_Ns_per_m           (the operator's grip, default 0)
    [coupling]     architecture = "position_position" | "position_force" | "wave" | "virtual_wall"
                   kp_N_per_m, kd_Ns_per_m, force_gain, wave_impedance_Ns_per_m,
                   passivity = "none" | "tdpa", position_scale, force_scale,
                   computation_delay_ticks (virtual_wall only)
    [channel]      delay_s, period_s, jitter_s, loss_good, loss_bad, p_good_to_bad, p_bad_to_good
                   (both directions); [channel.forward] / [channel.backward] override per direction
    [slave]        mass_kg, damping_Ns_per_m                    (the 1-DoF linearised slave)
    [environment]  stiffness_N_per_m, damping_Ns_per_m

For a 6-DoF preset the linearised 1-DoF loop uses the translational mass and damping. An unknown
section or key, or a value of the wrong type, is refused with the file, the key, the value and
what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from shared_control.clock import whole_ticks
from shared_control.errors import ScenarioError
from shared_control.teleop.channel import ChannelConfig

ARCHITECTURES = ("position_position", "position_force", "wave", "virtual_wall")
PASSIVITY = ("none", "tdpa")


@dataclass(frozen=True)
class MasterSection:
    preset: str = ""
    mass_kg: float = 0.2
    damping_Ns_per_m: float = 2.0
    tick_s: float = 1e-3


@dataclass(frozen=True)
class HandSection:
    stiffness_N_per_m: float = 0.0
    damping_Ns_per_m: float = 0.0


@dataclass(frozen=True)
class CouplingSection:
    architecture: str = "position_position"
    kp_N_per_m: float = 2000.0
    kd_Ns_per_m: float = 5.0
    force_gain: float = 1.0
    wave_impedance_Ns_per_m: float = 20.0
    passivity: str = "none"
    position_scale: float = 1.0
    force_scale: float = 1.0
    computation_delay_ticks: int = 0


@dataclass(frozen=True)
class SlaveSection:
    mass_kg: float = 1.0
    damping_Ns_per_m: float = 2.0


@dataclass(frozen=True)
class EnvironmentSection:
    stiffness_N_per_m: float = 1e4
    damping_Ns_per_m: float = 0.0


@dataclass(frozen=True)
class TeleopScenario:
    """The validated teleoperation sections of one scenario file."""

    source: str
    master: MasterSection = field(default_factory=MasterSection)
    hand: HandSection = field(default_factory=HandSection)
    coupling: CouplingSection = field(default_factory=CouplingSection)
    forward: ChannelConfig = field(default_factory=ChannelConfig)
    backward: ChannelConfig = field(default_factory=ChannelConfig)
    slave: SlaveSection = field(default_factory=SlaveSection)
    environment: EnvironmentSection = field(default_factory=EnvironmentSection)


_SECTIONS = {"master": MasterSection, "hand": HandSection, "coupling": CouplingSection,
             "channel": ChannelConfig, "slave": SlaveSection, "environment": EnvironmentSection}
_CHANNEL_KEYS = [f.name for f in fields(ChannelConfig)]
_NONNEG = {"damping_Ns_per_m", "stiffness_N_per_m", "kd_Ns_per_m", "force_gain", "delay_s", "jitter_s"}
_POSITIVE = {"mass_kg", "tick_s", "kp_N_per_m", "wave_impedance_Ns_per_m", "position_scale", "force_scale", "period_s"}


def _value(src: str, where: str, key: str, value: Any, default: Any) -> Any:
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ScenarioError(f"{src}: {where}.{key} = {value!r}: expected a string")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ScenarioError(f"{src}: {where}.{key} = {value!r}: expected a whole number >= 0")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{src}: {where}.{key} = {value!r}: expected a finite number")
    v = float(value)
    if key in _POSITIVE and v <= 0:
        raise ScenarioError(f"{src}: {where}.{key} = {value!r}: expected a number > 0")
    if (key in _NONNEG or key.startswith(("loss", "p_"))) and v < 0:
        raise ScenarioError(f"{src}: {where}.{key} = {value!r}: expected a number >= 0")
    return v


def _section(src: str, where: str, cls: type, table: Any, skip: tuple[str, ...] = ()) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"{src}: [{where}] must be a table, got {table!r}")
    defaults = cls()
    names = [f.name for f in fields(cls)]
    out = {}
    for key, value in table.items():
        if key in skip:
            continue
        if key not in names:
            raise ScenarioError(f"{src}: unknown key {where}.{key} = {value!r}; allowed: {', '.join(names + list(skip))}")
        out[key] = _value(src, where, key, value, getattr(defaults, key))
    try:
        return cls(**out)
    except ValueError as exc:
        raise ScenarioError(f"{src}: [{where}]: {exc}") from None


def parse_teleop_sections(data: dict[str, Any], source: str = "<scenario>") -> TeleopScenario:
    """Validate the teleoperation sections of a parsed scenario (``data`` from ``tomllib``)."""
    for key in data:
        if key not in _SECTIONS:
            raise ScenarioError(f"{source}: unknown section [{key}]; allowed: {', '.join(_SECTIONS)}")
    master_t = dict(data.get("master", {}))
    if "preset" in master_t:
        from shared_control.teleop.masters import load_presets

        presets = load_presets()
        name = master_t["preset"]
        if name not in presets:
            raise ScenarioError(f"{source}: master.preset = {name!r}: unknown; allowed: {', '.join(sorted(presets))}")
        p = presets[name]
        master_t.setdefault("mass_kg", p.mass_kg)
        master_t.setdefault("damping_Ns_per_m", p.damping_Ns_per_m)
    master = _section(source, "master", MasterSection, master_t)
    coupling = _section(source, "coupling", CouplingSection, data.get("coupling", {}))
    if coupling.architecture not in ARCHITECTURES:
        raise ScenarioError(f"{source}: coupling.architecture = {coupling.architecture!r}: unknown; allowed: {', '.join(ARCHITECTURES)}")
    if coupling.passivity not in PASSIVITY:
        raise ScenarioError(f"{source}: coupling.passivity = {coupling.passivity!r}: unknown; allowed: {', '.join(PASSIVITY)}")
    ch = data.get("channel", {})
    if not isinstance(ch, dict):
        raise ScenarioError(f"{source}: [channel] must be a table, got {ch!r}")
    both = {k: v for k, v in ch.items() if k not in ("forward", "backward")}
    _section(source, "channel", ChannelConfig, both)  # validates keys of the shared part
    dirs = {}
    for d in ("forward", "backward"):
        merged = dict(both)
        sub = ch.get(d, {})
        if not isinstance(sub, dict):
            raise ScenarioError(f"{source}: [channel.{d}] must be a table, got {sub!r}")
        for key, value in sub.items():
            if key not in _CHANNEL_KEYS:
                raise ScenarioError(f"{source}: unknown key channel.{d}.{key} = {value!r}; allowed: {', '.join(_CHANNEL_KEYS)}")
            merged[key] = value
        dirs[d] = _section(source, f"channel.{d}", ChannelConfig, merged)
    for d, cfg in dirs.items():
        for key in ("delay_s", "period_s", "jitter_s"):
            try:
                whole_ticks(f"channel.{d}.{key}", getattr(cfg, key), master.tick_s, allow_zero=key != "period_s")
            except ValueError as exc:
                raise ScenarioError(f"{source}: {exc}") from None
    return TeleopScenario(
        source=source, master=master,
        hand=_section(source, "hand", HandSection, data.get("hand", {})),
        coupling=coupling, forward=dirs["forward"], backward=dirs["backward"],
        slave=_section(source, "slave", SlaveSection, data.get("slave", {})),
        environment=_section(source, "environment", EnvironmentSection, data.get("environment", {})),
    )


def load_teleop_scenario(path: str | Path) -> TeleopScenario:
    """Read and validate a scenario file holding the teleoperation sections."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read the scenario file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML ({exc})") from None
    return parse_teleop_sections(data, str(p))
