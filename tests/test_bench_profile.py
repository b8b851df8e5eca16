"""``vbes bench selector --profile``: the time of a step broken down by part of the selector."""

from vbes.bench.selector import CONVOLUTIONS, format_profile, profile_selector


def test_profile_tiny_one_step():
    result = profile_selector("tiny", steps=1, scenes=1)
    for name, expected in (
        ("train", {"data", "lift", "encoder3d", "crop", "heads/keys", "losses", "backward", "optimizer"}),
        ("infer", {"data", "lift", "encoder3d", "crop", "heads/detector", "heads/keys", "boxes"}),
    ):
        r = result[name]
        parts = {p.name: p for p in r["parts"]}
        assert expected <= set(parts)
        assert r["step_ms"] > 0
        assert all(p.ms >= 0 and p.percent >= 0 for p in parts.values())
        assert sum(p.percent for p in parts.values()) <= 100 + 1
        assert all(op.startswith("aten::") for p in parts.values() for op, _ in p.top)
        assert 0 < len(r["top"]) <= 10
        conv = sum(t for op, t, _ in r["top"] if op in CONVOLUTIONS)
        assert conv <= r["conv_ms"] + 1e-9 and 0 < r["conv_ms"] < r["step_ms"]  # the top ones are part of it
    text = format_profile(result)
    assert "backward" in text and "top 10 aten ops" in text and text.count("convolutions (forward and backward)") == 2
