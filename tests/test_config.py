from dataclasses import dataclass, field
from typing import Literal

import pytest

from vbes.config import ConfigError, deep_merge, from_dict, to_dict


@dataclass
class Inner:
    size: int = 3
    mode: Literal["a", "b"] = "a"


@dataclass
class Outer:
    rate: float = 1.0
    inner: Inner = field(default_factory=Inner)
    pair: tuple[float, float] = (0.0, 1.0)


def test_from_dict_builds_nested_and_converts():
    cfg = from_dict(Outer, {"rate": 2, "inner": {"mode": "b"}, "pair": [1, 2]})
    assert cfg.rate == 2.0 and isinstance(cfg.rate, float)
    assert cfg.inner == Inner(3, "b")
    assert cfg.pair == (1.0, 2.0)
    assert from_dict(Outer, to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"speed": 1}, "speed: unknown option"),
        ({"inner": {"sise": 1}}, "inner.sise: unknown option"),
        ({"inner": {"size": "big"}}, "inner.size: expected an integer"),
        ({"inner": {"mode": "c"}}, "inner.mode: expected one of"),
        ({"pair": [1]}, "pair: expected 2 values"),
        ({"rate": True}, "rate: expected a number"),
    ],
)
def test_from_dict_errors_name_the_field(data, message):
    with pytest.raises(ConfigError) as err:
        from_dict(Outer, data)
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_deep_merge_merges_nested():
    assert deep_merge({"a": {"x": 1, "y": 2}, "b": 1}, {"a": {"y": 3}}, {"b": 2}) == {"a": {"x": 1, "y": 3}, "b": 2}


def test_read_json_refuses_bytes_that_are_not_text(tmp_path):
    from vbes.config import read_json

    path = tmp_path / "binary.json"
    path.write_bytes(b'{"a": 1, "b": "\xff\xfe"}')
    with pytest.raises(ConfigError, match=r"binary.json: not UTF-8 text \(byte 15\); expected a JSON file"):
        read_json(path)
