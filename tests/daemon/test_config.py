"""Config loading and validation: every key, every kind of bad value."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from foveate.daemon.bench.faults import bad_documents
from foveate.daemon.config import schema as C

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("key, value, doc", list(bad_documents()))
def test_every_bad_value_names_its_key(key: str, value: object, doc: dict) -> None:
    with pytest.raises(C.ConfigError) as info:
        C.from_dict(doc)
    assert info.value.key == key
    assert key in str(info.value) and repr(value) in str(info.value)


def test_unknown_keys_and_sections_list_what_is_allowed() -> None:
    with pytest.raises(C.ConfigError, match=r"loop\.speed: unknown key; allowed keys of \[loop\]"):
        C.from_dict({"loop": {"speed": 3}})
    with pytest.raises(C.ConfigError, match="unknown section"):
        C.from_dict({"lopp": {}})


def test_cross_key_constraints() -> None:
    with pytest.raises(C.ConfigError, match="axes"):
        C.from_dict({"axes": [{"name": "tilt"}, {"name": "pan", "id": 2}]})
    with pytest.raises(C.ConfigError, match=r"axes\[0\]\.min_deg"):
        C.from_dict(
            {"axes": [{"name": "pan", "min_deg": 10, "max_deg": 5}, {"name": "tilt", "id": 2}]}
        )
    with pytest.raises(C.ConfigError, match=r"axes\[0\]\.model"):
        C.from_dict({"bus": {"protocol": 1}})
    with pytest.raises(C.ConfigError, match="tracking.controller"):
        C.from_dict({"rig": {"simulated": False}, "tracking": {"controller": "oracle"}})
    with pytest.raises(C.ConfigError, match="camera.model"):
        C.from_dict({"rig": {"kind": "omni"}, "axes": [{"name": "rotation"}]})


def test_defaults_and_shipped_configs_load() -> None:
    default = C.load_default()
    assert default.rig.simulated and default.tracking.controller == "exact"
    assert (ROOT / "daemon" / "config" / "default.toml").read_text() == (
        ROOT / "config" / "default.toml"
    ).read_text()
    for f in sorted((ROOT / "config").glob("*.toml")):
        cfg = C.load(f)
        assert isinstance(cfg, C.Config)
    with pytest.raises(dataclasses.FrozenInstanceError):
        default.loop.rate_hz = 1.0  # type: ignore[misc]


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(C.ConfigError, match="cannot read"):
        C.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[loop\nrate_hz = 1")
    with pytest.raises(C.ConfigError, match="not valid TOML"):
        C.load(bad)


def test_reference_documentation_is_current() -> None:
    assert (ROOT / "docs" / "config.md").read_text() == C.reference_markdown()
