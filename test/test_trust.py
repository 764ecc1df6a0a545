"""Signed messages: keystore files, envelopes, the sender binding and what is refused."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from gaca_ros.cli import main as gaca
from gaca_ros.wire.trust import (COORDINATOR_IDENTITY, KEYSTORE_ENV, Keystore, Trust, TrustError,
                                 body_of, create_keystore, may_send, robot_identity)


@pytest.fixture(scope="module")
def keystore(tmp_path_factory: pytest.TempPathFactory) -> Keystore:
    return Keystore.load(create_keystore(tmp_path_factory.mktemp("ks") / "keys", robots=3))


def state_body(sender: int) -> str:
    return json.dumps({"kind": "state", "world_id": "w1", "round": 4, "sender": sender})


def test_keystore_has_a_private_key_per_identity_readable_by_owner_only(
        keystore: Keystore) -> None:
    assert set(keystore.keys) == {"robot/0", "robot/1", "robot/2", COORDINATOR_IDENTITY,
                                  "oracle",
                                  "task_source/0"}
    assert set(keystore.exchange) == {"robot/0", "robot/1", "robot/2"}  # for the MACs
    for pem in (keystore.directory / "private").iterdir():
        assert stat.S_IMODE(pem.stat().st_mode) == 0o600
    assert stat.S_IMODE((keystore.directory / "private").stat().st_mode) == 0o700


def test_create_never_overwrites(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="refusing to overwrite"):
        create_keystore(tmp_path, robots=2)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_signed_state_round_trips_and_binds_the_sender(keystore: Keystore) -> None:
    robot1 = Trust(keystore, robot_identity(1))
    receiver = Trust(keystore, robot_identity(0))
    signer, body = receiver.open(robot1.seal(state_body(1)))
    assert (signer, json.loads(body)["sender"]) == ("robot/1", 1)
    receiver.admit(signer, "state", json.loads(body))
    # robot 1's own valid signature does not let it speak as robot 2
    signer, body = receiver.open(robot1.seal(state_body(2)))
    with pytest.raises(TrustError, match="not_allowed"):
        receiver.admit(signer, "state", json.loads(body))


def signed_header(text: str) -> list[str]:
    return text.partition("\n")[0].split(" ")


def relabel(text: str, index: int, value: str) -> str:
    """``text`` with field ``index`` of its header line replaced by ``value``."""
    header, _, body = text.partition("\n")
    fields = header.split(" ")
    fields[index] = value
    return " ".join(fields) + "\n" + body


@pytest.mark.parametrize("tamper, cause", [
    (lambda t: t.replace('"sender": 1', '"sender": 2'), "bad_signature"),
    (lambda t: relabel(t, 1, "robot/2"), "bad_signature"),
    (lambda t: relabel(t, 1, "robot/9"), "unknown_signer"),
    (lambda t: relabel(t, 2, "***"), "bad_signature"),
    (lambda t: relabel(t, 0, "gaca/sig9"), "malformed"),
    (lambda t: " ".join(signed_header(t)[:2]) + "\n" + t.partition("\n")[2], "malformed"),
    (lambda t: t.partition("\n")[0], "malformed"),
    (lambda t: t.partition("\n")[2], "unsigned"),
])
def test_tampered_signed_texts_are_refused(keystore: Keystore, tamper, cause: str) -> None:
    text = Trust(keystore, robot_identity(1)).seal(state_body(1))
    assert text.startswith("gaca/sig1 robot/1 ") and text.endswith("\n" + state_body(1))
    receiver = Trust(keystore, robot_identity(0))
    assert receiver.open(text) == ("robot/1", state_body(1))
    with pytest.raises(TrustError) as info:
        receiver.open(tamper(text))
    assert (info.value.cause, info.value.reason) == (cause, "unauthenticated")


# ------------------------------------------------------- MACs on robots' states

def entries(text: str) -> dict[str, str]:
    """Receiver -> tag of a ``gaca/mac1`` text."""
    return dict(e.split("=", 1) for e in signed_header(text)[2:])


def with_entries(text: str, tags: dict[str, str]) -> str:
    header, _, body = text.partition("\n")
    fields = header.split(" ")[:2] + [f"{k}={v}" for k, v in tags.items()]
    return " ".join(fields) + "\n" + body


def test_a_state_carries_a_tag_per_other_robot_and_each_opens_its_own(
        keystore: Keystore) -> None:
    text = Trust(keystore, robot_identity(1)).seal_to_robots(state_body(1), range(3))
    assert signed_header(text)[:2] == ["gaca/mac1", "robot/1"]
    assert sorted(entries(text)) == ["0", "2"] and text.endswith("\n" + state_body(1))
    assert all(len(tag) == 16 for tag in entries(text).values())  # 96 bits, base64
    for receiver in (0, 2):
        trust = Trust(keystore, robot_identity(receiver))
        signer, body = trust.open(text)
        assert (signer, body) == ("robot/1", state_body(1))
        trust.admit(signer, "state", json.loads(body))
    # a valid tag of robot 1 does not let it speak as robot 2
    forged = Trust(keystore, robot_identity(1)).seal_to_robots(state_body(2), range(3))
    receiver = Trust(keystore, robot_identity(0))
    signer, body = receiver.open(forged)
    with pytest.raises(TrustError, match="not_allowed"):
        receiver.admit(signer, "state", json.loads(body))


def swap_body(text: str) -> str:
    return text.partition("\n")[0] + "\n" + state_body(1).replace('"round": 4', '"round": 5')


@pytest.mark.parametrize("tamper, cause", [
    (lambda t: with_entries(t, {"0": entries(t)["2"], "2": entries(t)["2"]}), "bad_mac"),
    (lambda t: with_entries(t, {"2": entries(t)["2"]}), "no_mac"),
    (lambda t: with_entries(t, {"00": entries(t)["0"], "2": entries(t)["2"]}), "no_mac"),
    (lambda t: with_entries(t, {"0": entries(t)["0"][:-1], "2": entries(t)["2"]}), "bad_mac"),
    (swap_body, "bad_mac"),
    (lambda t: t.replace('"round": 4', '"round": 5'), "bad_mac"),
    (lambda t: relabel(t, 1, "robot/2"), "bad_mac"),
    (lambda t: relabel(t, 1, "robot/9"), "unknown_signer"),
    (lambda t: relabel(t, 1, "coordinator"), "unknown_signer"),
    (lambda t: t.partition("\n")[0][:30], "malformed"),
    (lambda t: " ".join(signed_header(t)[:2]) + "\n" + t.partition("\n")[2], "malformed"),
    (lambda t: relabel(t, 0, "gaca/mac2"), "malformed"),
    (lambda t: "gaca/" + t.partition("\n")[2], "malformed"),
    (lambda t: t.partition("\n")[2], "unsigned"),
])
def test_tampered_macs_are_refused_with_their_cause(keystore: Keystore, tamper,
                                                    cause: str) -> None:
    text = Trust(keystore, robot_identity(1)).seal_to_robots(state_body(1), range(3))
    receiver = Trust(keystore, robot_identity(0))
    assert receiver.open(text)[0] == "robot/1"  # the untampered text passes
    with pytest.raises(TrustError) as info:
        receiver.open(tamper(text))
    assert (info.value.cause, info.value.reason) == (cause, "unauthenticated")


def test_a_tag_is_bound_to_its_direction_and_its_keystore(keystore: Keystore,
                                                          tmp_path: Path) -> None:
    """Robot 1's tag for robot 0 (key K_01 either way) does not pass as robot 0's for 1;
    another keystore's robot 1 has another pairwise key."""
    text = Trust(keystore, robot_identity(1)).seal_to_robots(state_body(0), range(2))
    reflected = with_entries(relabel(text, 1, "robot/0"), {"1": entries(text)["0"]})
    with pytest.raises(TrustError, match="bad_mac"):
        Trust(keystore, robot_identity(1)).open(reflected)
    other = Keystore.load(create_keystore(tmp_path / "other", robots=3))
    with pytest.raises(TrustError, match="bad_mac"):
        Trust(keystore, robot_identity(0)).open(
            Trust(other, robot_identity(1)).seal_to_robots(state_body(1), range(3)))


def test_pairwise_keys_agree_at_both_ends_and_differ_between_pairs(keystore: Keystore) -> None:
    macs = {k: keystore.peer_macs(robot_identity(k)) for k in range(3)}
    assert macs[0].key("robot/1") == macs[1].key("robot/0")
    assert macs[0].key("robot/1") != macs[0].key("robot/2") != macs[1].key("robot/2")
    assert keystore.peer_macs(COORDINATOR_IDENTITY) is None  # robots only
    assert macs[0].key(COORDINATOR_IDENTITY) is None


def test_a_node_without_an_exchange_key_cannot_take_tags(keystore: Keystore) -> None:
    text = Trust(keystore, robot_identity(1)).seal_to_robots(state_body(1), range(3))
    for trust in (Trust(keystore), Trust(keystore, COORDINATOR_IDENTITY)):
        with pytest.raises(TrustError) as info:
            trust.open(text)
        assert info.value.cause == "no_mac"


def version_1(root: Path) -> Path:
    """``root`` made a version-1 keystore (signing keys only), as written before MACs."""
    roster = json.loads((root / "roster.json").read_text())
    (root / "roster.json").write_text(json.dumps({"version": 1, "keys": roster["keys"]}))
    for pem in (root / "private").glob("*.x25519.pem"):
        pem.unlink()
    return root


def test_a_version_1_keystore_signs_states_and_still_refuses_forgeries(
        keystore: Keystore, tmp_path: Path) -> None:
    old = Keystore.load(version_1(create_keystore(tmp_path / "v1", robots=3)))
    assert old.exchange == {} and old.peer_macs(robot_identity(1)) is None
    text = Trust(old, robot_identity(1)).seal_to_robots(state_body(1), range(3))
    assert text.startswith("gaca/sig1 robot/1 ")
    receiver = Trust(old, robot_identity(0))
    assert receiver.open(text) == ("robot/1", state_body(1))
    with pytest.raises(TrustError, match="bad_signature"):
        receiver.open(text.replace('"sender": 1', '"sender": 2'))
    # a version-2 robot still takes a signed state (signatures are the stronger seal), and a
    # version-2 sender falls back to signing for a receiver that has no exchange key
    v2 = Trust(keystore, robot_identity(1))
    assert Trust(keystore, robot_identity(0)).open(v2.seal(state_body(1)))[0] == "robot/1"
    assert v2.seal_to_robots(state_body(1), [0, 2, 7]).startswith("gaca/sig1 ")


def test_body_of_reads_a_sealed_text_without_checking_it(keystore: Keystore) -> None:
    sender = Trust(keystore, robot_identity(1))
    for text in (sender.seal(state_body(1)), sender.seal_to_robots(state_body(1), range(3)),
                 state_body(1)):
        assert body_of(text) == state_body(1)


@pytest.mark.parametrize("edit, message", [
    (lambda r: r | {"version": 1}, "expected"),
    (lambda r: {k: v for k, v in r.items() if k != "exchange"}, "expected"),
    (lambda r: r | {"exchange": r["exchange"] | {"oracle": r["exchange"]["robot/0"]},
                    "keys": {k: v for k, v in r["keys"].items() if k != "oracle"}},
     "without a signing key"),
    (lambda r: r | {"exchange": {"robot/0": "AAAA"}}, "bad roster.json"),
])
def test_a_bad_version_2_roster_is_refused(tmp_path: Path, edit, message: str) -> None:
    root = create_keystore(tmp_path / "ks", robots=1)
    roster = json.loads((root / "roster.json").read_text())
    (root / "roster.json").write_text(json.dumps(edit(roster)))
    with pytest.raises(ValueError, match=message):
        Keystore.load(root)


def test_a_key_from_another_keystore_is_refused(keystore: Keystore, tmp_path: Path) -> None:
    other = Keystore.load(create_keystore(tmp_path / "other", robots=3))
    with pytest.raises(TrustError, match="bad_signature"):
        Trust(keystore).open(Trust(other, robot_identity(1)).seal(state_body(1)))


@pytest.mark.parametrize("identity, kind, body, allowed", [
    ("coordinator", "world", {}, True),
    ("robot/1", "world", {}, False),
    ("task_source/0", "task", {}, True),
    ("task_source/0", "state", {"sender": 0}, False),
    ("robot/1", "result", {"robot": 1}, True),
    ("robot/1", "result", {"robot": True}, False),
    ("oracle", "oracle", {}, True),
    ("oracle", "world", {}, False),
])
def test_who_may_send_what(identity: str, kind: str, body: dict, allowed: bool) -> None:
    assert may_send(identity, kind, body) is allowed


def test_without_a_keystore_everything_passes_through() -> None:
    trust = Trust()
    assert not trust.enabled
    assert trust.seal("x") == "x" and trust.open("x") == (None, "x")
    trust.admit(None, "state", {"sender": 5})


def test_keystore_parameter_falls_back_to_the_environment(
        keystore: Keystore, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEYSTORE_ENV, str(keystore.directory))
    assert Trust.from_parameter("", robot_identity(0)).enabled
    monkeypatch.delenv(KEYSTORE_ENV)
    assert not Trust.from_parameter("", robot_identity(0)).enabled


def test_signer_refuses_a_private_key_that_is_not_the_rosters(tmp_path: Path) -> None:
    root = create_keystore(tmp_path / "ks", robots=2)
    other = create_keystore(tmp_path / "ks2", robots=2)
    os.replace(other / "private" / "robot_1.pem", root / "private" / "robot_1.pem")
    with pytest.raises(ValueError, match="does not match"):
        Keystore.load(root).signer("robot/1")
    with pytest.raises(ValueError, match="not on the roster"):
        Keystore.load(root).signer("robot/7")


def test_bad_roster_is_refused_with_the_file_named(tmp_path: Path) -> None:
    root = create_keystore(tmp_path / "ks", robots=1)
    (root / "roster.json").write_text('{"version": 1, "keys": {"pilot": "AAAA"}}')
    with pytest.raises(ValueError, match="roster.json.*'pilot' is not an identity"):
        Keystore.load(root)


def test_cli_creates_and_lists(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert gaca(["keystore", "create", str(tmp_path / "k"), "--robots", "2"]) == 0
    assert gaca(["keystore", "list", str(tmp_path / "k")]) == 0
    out = capsys.readouterr()
    assert out.out.splitlines() == ["coordinator", "oracle", "robot/0 +exchange",
                                    "robot/1 +exchange", "task_source/0"]
    assert "wrote 5 signing and 2 exchange key pairs" in out.err
    assert gaca(["keystore", "create", str(tmp_path / "k"), "--robots", "2"]) == 2
