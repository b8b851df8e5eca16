"""The model zoo out of the wheel: shipped policies in the data package vbes-zoo (the
repository's zoo/), the user's zoo under $VBES_CACHE_DIR, one lookup for zoo: paths, and
`zoo add` writing to the user's zoo or a given folder, never into the shipped one."""

from __future__ import annotations

import hashlib
import json
import sysconfig
import tomllib
from pathlib import Path

import pytest

from vbes.behaviors import zoo
from vbes.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]

#: sha256 of the shipped policies, recorded from src/vbes/zoo/push/ before the move to zoo/push/.
POLICY_SHA256 = {
    "generalist": "dda677a67549d6fc122b441c9050ad3dfb37c5756ad5c7fd8838b9ab14744b50",
    "specialist-00-bottle-side": "55ec1d45270304bd54f01a9cfb95e4bfba103f2cc039068935b21971143bdb50",
    "specialist-01-bottle": "615eb886a12e41205613941b83b3752b2b293098d6a1344a8d961799bda54c2a",
    "specialist-02-bus": "0ec5235bfbb05b4b37b5281a8870bc42748401e9210aa6c72f2c6f3c132c90d6",
    "specialist-03-can": "e312133d1c0936cffde05fef3bbb1a093470050ac810f9e470885626234a159e",
    "specialist-04-car": "e60be90a9ee2bc2c7c9b568a27739645fd9c69806d2ea0f6c8218ed62defa50b",
    "specialist-05-earphone": "2d389eeb5898d5a435daf2d2ea71eab42337a002f0d630b5b94e078ae30dd1db",
    "specialist-06-knife": "77769a19e34633868464b6b6eaa4908636dc03919ca39601fa21a88c38ac243e",
    "specialist-07-mug": "cda687f58d6472f12a1c1b24c76d47a44cf47b869fdabbd484955745c214d62a",
}
#: library_digest(library_spec("push-zoo"))["behaviors"] of the learned members before the move:
#: stores collected with push-zoo then must still resume.
BEHAVIOR_DIGESTS = {
    "generalist": "ec551c53df36b04ba059737a1adb2b311b0c8b918391ecb91ec0c5ae6ce37360",
    "specialist-00-bottle-side": "450208c827f7714f8620ce7b750fe2a534fd2ee893a354de732e50e826d37353",
    "specialist-01-bottle": "c8c2fb6b16359bd8f381ea5199ec9cc5965b95c2582694292f33371f189018da",
    "specialist-02-bus": "728172e5becaad5af183bd196b96570646d6b05b4d05388bcc26ad1429b2ce94",
    "specialist-03-can": "44ca147a3aede07c99beb14ea9f76cd254c8d2d82814c6f7cc8663ea7d711e3c",
    "specialist-04-car": "982fbad60ba696c2fc34344044c27de820074c9ab8ead19ea2f265c8bba8615b",
    "specialist-05-earphone": "f0234fc89cf88fe2ebabc54411dd3895d7c1a833b8cfbf2c60fe2676ccf1ae51",
    "specialist-06-knife": "65f0df1df91b057564f491a4ad5608a0fd31d2d9e3aff1ed996d00279e1ca031",
    "specialist-07-mug": "fab5d16013aeb12706943d926a97b2a3455f50ed8fc21b47d5bb5e0aba560853",
}


@pytest.fixture
def user_zoo(tmp_path, monkeypatch) -> Path:
    """An empty user zoo under a fresh VBES_CACHE_DIR, VBES_ZOO_DIR unset."""
    monkeypatch.delenv("VBES_ZOO_DIR", raising=False)
    monkeypatch.setenv("VBES_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "zoo"


def shipped() -> Path:
    folder = zoo.shipped_dir()
    assert folder is not None, "the data package vbes_zoo is not installed (pip install -e ./zoo)"
    return folder


def listing(folder: Path) -> list[tuple[str, int, int]]:
    return sorted((str(p.relative_to(folder)), p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*"))


def fake_entry(root: Path, name: str, algo: str = "sac") -> Path:
    d = root / "push" / name
    d.mkdir(parents=True)
    (d / "card.json").write_text(json.dumps({"name": name, "algo": algo}))
    for f in zoo.FILES:
        (d / f).write_text(f"{name} {f}")
    return d


def fake_run(tmp_path: Path, name: str = "mine") -> tuple[Path, Path]:
    """A finished train-push run (the shipped generalist's config, renamed; tiny stand-in files)
    and a success.csv in which it is a column."""
    run = tmp_path / "runs" / name
    run.mkdir(parents=True)
    config = json.loads((shipped() / "push" / "generalist" / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "name": name, "out": str(run.parent)}))
    (run / "policy.zip").write_bytes(b"not a policy")
    (run / "curve.csv").write_text("steps,success\n10,0.5\n")
    (run / "summary.json").write_text(json.dumps({"steps": 10}))
    csv = tmp_path / "success.csv"
    csv.write_text(f"configuration,category,pose,seed,{name}\n0,can,upright,0,1\n1,mug,side,0,0\n")
    return run, csv


def test_the_shipped_zoo_is_a_data_package_of_its_own_not_in_vbes():
    assert shipped().resolve() == (ROOT / "zoo").resolve()  # the editable install of ./zoo
    assert sorted(d.name for d in (shipped() / "push").iterdir()) == sorted(POLICY_SHA256)
    assert not (ROOT / "src" / "vbes" / "zoo").exists()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "zoo/**/*" not in json.dumps(project["tool"]["setuptools"].get("package-data", {}))
    data = tomllib.loads((ROOT / "zoo" / "pyproject.toml").read_text())
    assert data["project"]["name"] == zoo.DATA_DISTRIBUTION
    assert data["tool"]["setuptools"]["packages"] == [zoo.DATA_PACKAGE]
    assert "pip install -q -e ./zoo" in (ROOT / "scripts" / "setup.sh").read_text()


def test_resolution_order_env_dir_alone_else_user_zoo_shadowing_the_shipped_one(user_zoo, tmp_path, monkeypatch):
    ship = shipped()
    assert zoo.folders() == [user_zoo, ship] and zoo.zoo_dir() == user_zoo
    assert zoo.resolve("zoo:push/generalist/policy.zip") == ship / "push" / "generalist" / "policy.zip"
    assert zoo.resolve("runs/x/policy.zip") == Path("runs/x/policy.zip")
    assert list(zoo.entries("push")) == sorted(POLICY_SHA256)
    # a user entry of a shipped name shadows it (all its files: entries never mix folders)
    mine = fake_entry(user_zoo, "generalist")
    fake_entry(user_zoo, "mine")
    (mine / "curve.csv").unlink()
    assert zoo.resolve("zoo:push/generalist/policy.zip") == mine / "policy.zip"
    assert zoo.resolve("zoo:push/generalist/curve.csv") == mine / "curve.csv"
    assert zoo.resolve("zoo:push/generalist") == mine
    assert zoo.resolve("zoo:push/specialist-03-can/policy.zip").parent.parent.parent == ship
    cards = zoo.entries("push")
    assert list(cards) == sorted([*POLICY_SHA256, "mine"]) and cards["generalist"]["algo"] == "sac"
    from vbes.behaviors.library import library_spec

    learned = {b.name: b for b in library_spec("push-zoo").behaviors if b.kind == "sb3-policy"}
    assert len(learned) == 10 and learned["generalist"].params["algo"] == "sac"
    # an entry nowhere resolves into the last folder (the caller then says "no such file")
    assert zoo.resolve("zoo:push/nope/policy.zip") == ship / "push" / "nope" / "policy.zip"
    # VBES_ZOO_DIR is the whole zoo: neither the user's nor the shipped one is searched
    private = tmp_path / "private"
    monkeypatch.setenv("VBES_ZOO_DIR", str(private))
    assert zoo.folders() == [private] and zoo.zoo_dir() == private and zoo.entries("push") == {}
    assert zoo.resolve("zoo:push/generalist/policy.zip") == private / "push" / "generalist" / "policy.zip"
    fake_entry(private, "only")
    assert list(zoo.entries("push")) == ["only"]


def test_add_writes_to_the_user_zoo_or_the_given_folder_never_the_shipped_one(user_zoo, tmp_path):
    from vbes.workflows import zoo as workflow

    before = listing(shipped())
    run, csv = fake_run(tmp_path)
    dest = workflow.add(run, evaluation=csv)
    assert dest == user_zoo / "push" / "mine"
    assert sorted(p.name for p in dest.iterdir()) == sorted([*zoo.FILES, "card.json"])
    card = json.loads((dest / "card.json").read_text())
    assert card["success_on_training_configurations"]["n"] == 2 and card["name"] == "mine"
    assert zoo.resolve("zoo:push/mine/policy.zip") == dest / "policy.zip" and "mine" in zoo.entries("push")
    elsewhere = workflow.add(run, name="other", evaluation=csv, zoo=tmp_path / "elsewhere")
    assert elsewhere == tmp_path / "elsewhere" / "push" / "other" and (elsewhere / "card.json").is_file()
    assert "other" not in zoo.entries("push")  # a folder of one's own is not searched
    for bad in (shipped(), shipped() / "push", Path(sysconfig.get_path("purelib")) / "zoo"):
        with pytest.raises(ConfigError, match=r"zoo add: .* is inside (the shipped zoo|site-packages)"):
            workflow.add(run, name="generalist", evaluation=csv, zoo=bad)
    assert listing(shipped()) == before
    assert not (Path(sysconfig.get_path("purelib")) / "zoo").exists()
    with pytest.raises(ConfigError, match=r"no entry 'nope' \(known: .*generalist.*mine"):
        workflow.retrain("nope", str(tmp_path / "retrain"))
    with pytest.raises(ConfigError, match=r"no entry 'mine' \(known: other; searched"):
        workflow.retrain("mine", str(tmp_path / "retrain"), zoo=tmp_path / "elsewhere")


def test_a_missing_data_package_is_a_one_line_error(user_zoo, tmp_path, monkeypatch):
    from vbes.behaviors.library import library_spec
    from vbes.behaviors.push import load_policy

    monkeypatch.setattr(zoo, "DATA_PACKAGE", "vbes_zoo_not_installed")
    assert zoo.shipped_dir() is None and zoo.folders() == [user_zoo]
    for call in (
        lambda: zoo.resolve("zoo:push/generalist/policy.zip"),
        lambda: library_spec("push-zoo"),
        lambda: load_policy("zoo:push/generalist/policy.zip", "td3"),
    ):
        with pytest.raises(ConfigError, match="shipped model zoo is not installed") as err:
            call()
        assert "\n" not in str(err.value) and "vbes_zoo_not_installed" in str(err.value)
    assert zoo.entries("push") == {}
    # the user's own entries and plain paths need no data package
    mine = fake_entry(user_zoo, "mine")
    assert zoo.resolve("zoo:push/mine/policy.zip") == mine / "policy.zip" and list(zoo.entries("push")) == ["mine"]
    assert zoo.resolve("runs/x/policy.zip") == Path("runs/x/policy.zip")
    monkeypatch.setenv("VBES_ZOO_DIR", str(tmp_path / "private"))
    assert zoo.resolve("zoo:push/a/policy.zip") == tmp_path / "private" / "push" / "a" / "policy.zip"


def test_push_zoo_resolves_the_moved_policies_to_the_same_bytes_and_digests(user_zoo):
    from vbes.behaviors.base import library_digest
    from vbes.behaviors.library import library_spec

    spec = library_spec("push-zoo")
    learned = [b for b in spec.behaviors if b.kind == "sb3-policy"]
    assert [b.name for b in learned] == sorted(POLICY_SHA256)
    for b in learned:
        assert b.params["checkpoint"] == f"zoo:push/{b.name}/policy.zip"
        path = zoo.resolve(b.params["checkpoint"])
        assert path.is_file() and path.parent.parent.parent == shipped()
        assert hashlib.sha256(path.read_bytes()).hexdigest() == POLICY_SHA256[b.name]
    digests = library_digest(spec)["behaviors"]
    assert {name: digests[name] for name in BEHAVIOR_DIGESTS} == BEHAVIOR_DIGESTS
