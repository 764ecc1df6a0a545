"""Sender identity on the wire: keystores, sealed texts and their checks.

The Fast DDS in the Jazzy pip wheels is built without DDS Security, so SROS 2 cannot
authenticate anyone here. This module authenticates at the application layer instead,
opt-in the way SROS 2's keystore is: ``gaca keystore create DIR --robots N`` writes an
Ed25519 key pair per robot, the coordinator, the oracle and each task source, an X25519
key-exchange pair per robot, and a roster of the public keys; a node given the keystore
seals everything it publishes and drops every message that is not sealed, sealed by an
identity not on the roster, or sealed by someone who may not say what it says.

Two seals, both a short ASCII header line followed by the message's JSON text untouched (the
receiver splits off the line and hands the rest to the codec, which parses it once)::

More (design notes, measurements): docs/modules.md, ``gaca_ros.wire.trust``.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import (Ed25519PrivateKey,
                                                               Ed25519PublicKey)
from cryptography.hazmat.primitives.asymmetric.types import PrivateKeyTypes
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.kdf.hkdf import HKDF

#: Environment variable naming a keystore, the way ``ROS_SECURITY_KEYSTORE`` does for SROS 2.
KEYSTORE_ENV = "GACA_KEYSTORE"
#: Roster file inside a keystore directory: identity -> base64 raw public key.
ROSTER_FILE = "roster.json"
#: Directory of private keys inside a keystore (PEM files, mode 0600).
PRIVATE_DIR = "private"
#: Roster version written: 2 adds the robots' X25519 exchange keys (``"exchange"``);
#: version 1 (signing keys only) is still read, and its robots sign their states.
ROSTER_VERSION = 2
_ROSTER_FIELDS: dict[object, set[str]] = {1: {"version", "keys"},
                                          2: {"version", "keys", "exchange"}}
#: Role identities that are not numbered.
COORDINATOR_IDENTITY = "coordinator"
ORACLE_IDENTITY = "oracle"
#: Bytes of one receiver's tag in a ``mac1`` header (96 bits: an online forgery succeeds
#: with probability 2**-96 per try, and a tag is 16 base64 characters).
MAC_BYTES = 12

_SIGNED = "gaca/sig1"
_MACED = "gaca/mac1"
_SEAL_PREFIX = "gaca/"
_SIG_DOMAIN = b"gaca_ros/signed/v1\0"
_MAC_DOMAIN = b"gaca_ros/mac/v1\0"
_PAIR_INFO = b"gaca_ros/pairwise/v1\0"
_IDENTITY = re.compile(r"(robot|task_source)/(0|[1-9][0-9]{0,5})|coordinator|oracle")
#: Message kinds each role may sign; a state or result must also carry the signer's robot id.
_MAY_SIGN = {
    "robot": frozenset({"state", "result", "task_done", "fleet_state"}),
    "task_source": frozenset({"task", "cancel", "robot_control"}),
    COORDINATOR_IDENTITY: frozenset({"world", "task", "cancel", "robot_control"}),
    ORACLE_IDENTITY: frozenset({"oracle"}),
}


#: The drop counter of every message refused here, whatever the cause.
UNAUTHENTICATED = "unauthenticated"


class TrustError(ValueError):
    """A message that must be dropped (counted as ``unauthenticated``); ``cause`` says why:
    ``unsigned``, ``malformed``, ``unknown_signer``, ``bad_signature``, ``no_mac`` (no tag
    for this receiver, or it holds no exchange key), ``bad_mac`` or ``not_allowed``."""

    reason = UNAUTHENTICATED

    def __init__(self, cause: str, detail: str) -> None:
        super().__init__(f"{cause}: {detail}")
        self.cause = cause
        self.detail = detail


def robot_identity(robot_id: int) -> str:
    return f"robot/{robot_id}"


def task_source_identity(index: int) -> str:
    return f"task_source/{index}"


def check_identity(identity: str) -> str:
    """An identity is ``robot/K``, ``task_source/K``, ``coordinator`` or ``oracle``."""
    if not isinstance(identity, str) or not _IDENTITY.fullmatch(identity):
        raise ValueError(f"'{identity}' is not an identity (robot/K, task_source/K, "
                         f"{COORDINATOR_IDENTITY}, {ORACLE_IDENTITY})")
    return identity


def role(identity: str) -> str:
    return identity.split("/", 1)[0]


def may_send(identity: str, kind: str, body: Mapping[str, Any]) -> bool:
    """Whether ``identity`` may sign a message of ``kind`` with this ``body``.

    A robot speaks only for itself: the body's ``sender`` (states) or ``robot`` (results and
    fleet messages) must be the signer's own id, so a valid signature of robot 3 does not let
    robot 3 publish a state as robot 2.
    """
    allowed = _MAY_SIGN.get(role(identity), frozenset())
    if kind not in allowed:
        return False
    if role(identity) != "robot":
        return True
    own = int(identity.split("/", 1)[1])
    claimed = body.get("sender", body.get("robot"))
    return isinstance(claimed, int) and not isinstance(claimed, bool) and claimed == own


def _private_path(directory: Path, identity: str, suffix: str = "") -> Path:
    return directory / PRIVATE_DIR / (identity.replace("/", "_") + suffix + ".pem")


#: File suffix of a robot's X25519 exchange key beside its Ed25519 signing key.
_EXCHANGE_SUFFIX = ".x25519"


def _raw(public: Ed25519PublicKey | X25519PublicKey) -> bytes:
    return public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def _write_private(path: Path, key: Ed25519PrivateKey | X25519PrivateKey) -> str:
    """Write ``key`` to a new 0600 file; the base64 raw public key for the roster."""
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(pem)
    return base64.b64encode(_raw(key.public_key())).decode("ascii")


def create_keystore(directory: str | Path, *, robots: int, task_sources: int = 1) -> Path:
    """Write a new keystore: a signing key pair per robot, coordinator, oracle and task
    source, and an exchange key pair per robot (for the MACs on states).

    Refuses a directory that exists and is not empty: a keystore is never overwritten (the
    old private keys would be gone and every deployed robot locked out).
    """
    if robots < 1:
        raise ValueError("a keystore needs at least one robot")
    if task_sources < 0:
        raise ValueError("task_sources must not be negative")
    root = Path(directory)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise ValueError(f"{root} exists and is not an empty directory; refusing to overwrite")
    robot_ids = [robot_identity(k) for k in range(robots)]
    identities = [*robot_ids, COORDINATOR_IDENTITY, ORACLE_IDENTITY,
                  *(task_source_identity(k) for k in range(task_sources))]
    (root / PRIVATE_DIR).mkdir(parents=True, exist_ok=True)
    os.chmod(root / PRIVATE_DIR, 0o700)
    keys = {identity: _write_private(_private_path(root, identity),
                                     Ed25519PrivateKey.generate()) for identity in identities}
    exchange = {identity: _write_private(_private_path(root, identity, _EXCHANGE_SUFFIX),
                                         X25519PrivateKey.generate()) for identity in robot_ids}
    roster = {"version": ROSTER_VERSION, "keys": keys, "exchange": exchange}
    (root / ROSTER_FILE).write_text(json.dumps(roster, indent=1) + "\n", encoding="utf-8")
    return root


def _split(text: str | bytes) -> tuple[str, str, str, str]:
    """(scheme, sealing identity, the header's rest, body) of a sealed text.

    Only the header line is looked at; the body is returned as it came, for the codec.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise TrustError("unsigned", "not a sealed text (not UTF-8)") from None
    if not text.startswith(_SEAL_PREFIX):
        raise TrustError("unsigned", "message is not sealed")
    header, newline, body = text.partition("\n")
    scheme, _, rest = header.partition(" ")
    by, _, fields = rest.partition(" ")
    if not newline or scheme not in (_SIGNED, _MACED) or not by or not fields:
        raise TrustError("malformed", f"bad header line {header[:80]!r}")
    return scheme, by, fields, body


@dataclass(frozen=True)
class Signer:
    """Signs outgoing message texts as one identity."""

    identity: str
    _key: Ed25519PrivateKey

    def sign(self, body: str) -> str:
        """``body`` sealed with this identity's signature (``gaca/sig1`` header)."""
        signature = self._key.sign(_signed_bytes(self.identity, body.encode("utf-8")))
        return f"{_SIGNED} {self.identity} {base64.b64encode(signature).decode('ascii')}\n{body}"


def _signed_bytes(identity: str, body: bytes) -> bytes:
    return _SIG_DOMAIN + identity.encode("ascii") + b"\0" + body


class Verifier:
    """Checks signatures against a roster of public keys."""

    def __init__(self, keys: Mapping[str, Ed25519PublicKey]) -> None:
        self._keys = dict(keys)

    def check(self, by: str, signature: str, body: str) -> None:
        """Raise :class:`TrustError` unless ``signature`` is ``by``'s on ``body``."""
        key = self._keys.get(by)
        if key is None:
            raise TrustError("unknown_signer", f"'{by}' is not on the roster")
        try:
            key.verify(base64.b64decode(signature, validate=True),
                       _signed_bytes(by, body.encode("utf-8")))
        except (ValueError, InvalidSignature):
            raise TrustError("bad_signature", f"signature of '{by}' does not verify") from None


def pairwise_key(own: str, own_key: X25519PrivateKey, peer: str,
                 peer_key: X25519PublicKey) -> bytes:
    """The 32-byte key two identities share: HKDF-SHA256 of their X25519 secret, its info
    naming both identities in sorted order (so both ends derive the same key, and the key of
    one pair is never another's)."""
    first, second = sorted((own, peer))
    info = _PAIR_INFO + first.encode("ascii") + b"\0" + second.encode("ascii")
    return HKDF(algorithm=hashes.SHA256(), length=32, salt=None,
                info=info).derive(own_key.exchange(peer_key))


def _tag_prefix(key: bytes, sender: str, receiver: str) -> hashlib.blake2b:
    """The keyed BLAKE2b of one direction of a pair, fed the domain and both identities (the
    direction is in the input, so a tag from a to b never passes as one from b to a); each
    tag copies it and adds the body digest."""
    return hashlib.blake2b(b"%s%s\0%s\0" % (_MAC_DOMAIN, sender.encode("ascii"),
                                           receiver.encode("ascii")),
                           key=key, digest_size=MAC_BYTES)


def _tag(prefix: hashlib.blake2b, digest: bytes) -> str:
    mac = prefix.copy()
    mac.update(digest)
    return base64.urlsafe_b64encode(mac.digest()).decode("ascii")


def _digest(body: str) -> bytes:
    return hashlib.sha256(body.encode("utf-8")).digest()


class PeerMacs:
    """One robot's MAC keys to the other robots: seals a text with a tag per receiver and
    checks the tag addressed to it. Pairwise keys, and each direction's keyed hash, are
    derived on first use and kept (they are only ever copied, so threads may share them)."""

    def __init__(self, identity: str, private: X25519PrivateKey,
                 exchange: Mapping[str, X25519PublicKey]) -> None:
        self.identity = identity
        self._number = int(identity.split("/", 1)[1])
        self._label = f"{self._number}="
        self._private = private
        self._exchange = dict(exchange)
        self._keys: dict[str, bytes] = {}
        self._to: dict[int, tuple[str, hashlib.blake2b]] = {}  # robot -> (label, prefix)
        self._from: dict[str, hashlib.blake2b] = {}  # sender -> prefix

    def key(self, peer: str) -> bytes | None:
        """The key shared with ``peer``; ``None`` when it has no exchange key."""
        key = self._keys.get(peer)
        if key is None and peer in self._exchange:
            key = self._keys[peer] = pairwise_key(self.identity, self._private, peer,
                                                  self._exchange[peer])
        return key

    def _outgoing(self, robot: int) -> tuple[str, hashlib.blake2b] | None:
        out = self._to.get(robot)
        if out is None:
            receiver = robot_identity(robot)
            key = self.key(receiver)
            if key is None:
                return None
            out = self._to[robot] = (f"{robot}=", _tag_prefix(key, self.identity, receiver))
        return out

    def seal(self, body: str, robots: Iterable[int]) -> str | None:
        """``body`` with a tag for each robot of ``robots`` but this one (``gaca/mac1``);
        ``None`` when one of them has no exchange key (then it is signed instead)."""
        receivers = []
        for robot in robots:
            if robot != self._number:
                out = self._outgoing(robot)
                if out is None:
                    return None
                receivers.append(out)
        digest = _digest(body)
        entries = " ".join(label + _tag(prefix, digest) for label, prefix in receivers)
        return f"{_MACED} {self.identity} {entries or '-'}\n{body}"

    def check(self, by: str, entries: str, body: str) -> None:
        """Raise :class:`TrustError` unless ``entries`` holds ``by``'s valid tag for this
        robot on ``body``; the other receivers' tags are not looked at."""
        prefix = self._from.get(by)
        if prefix is None:
            key = self.key(by)
            if key is None:
                raise TrustError("unknown_signer", f"'{by}' has no exchange key on the roster")
            prefix = self._from[by] = _tag_prefix(key, by, self.identity)
        at = f" {entries}".find(f" {self._label}")
        if at < 0:
            raise TrustError("no_mac", f"'{by}' sent no tag for {self.identity}")
        tag = entries[at + len(self._label):].partition(" ")[0]
        if not hmac.compare_digest(tag.encode("ascii", "replace"),
                                   _tag(prefix, _digest(body)).encode("ascii")):
            raise TrustError("bad_mac", f"the tag of '{by}' for {self.identity} does not "
                             "verify")


@dataclass(frozen=True)
class Keystore:
    """A keystore directory: the roster every node reads, private keys by identity.

    ``exchange`` holds the robots' X25519 public keys (empty for a version-1 roster).
    """

    directory: Path
    keys: Mapping[str, Ed25519PublicKey]
    exchange: Mapping[str, X25519PublicKey] = field(default_factory=dict)

    @classmethod
    def load(cls, directory: str | Path) -> Keystore:
        root = Path(directory)
        path = root / ROSTER_FILE
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            fields = _ROSTER_FIELDS.get(data.get("version")) if isinstance(data, dict) else None
            if fields is None or set(data) != fields or \
                    not all(isinstance(data[k], dict) for k in ("keys", "exchange") if k in data):
                raise ValueError("expected {'version': 1, 'keys': {...}} or "
                                 "{'version': 2, 'keys': {...}, 'exchange': {...}}")
            keys = {check_identity(identity): Ed25519PublicKey.from_public_bytes(
                base64.b64decode(raw, validate=True)) for identity, raw in data["keys"].items()}
            exchange = {identity: X25519PublicKey.from_public_bytes(
                base64.b64decode(raw, validate=True))
                for identity, raw in data.get("exchange", {}).items()}
            stray = sorted(set(exchange) - set(keys))
            if stray:
                raise ValueError(f"exchange keys of identities without a signing key: {stray}")
        except OSError as exc:
            raise ValueError(f"keystore {root}: cannot read {ROSTER_FILE}: {exc}") from None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"keystore {root}: bad {ROSTER_FILE}: {exc}") from None
        return cls(root, keys, exchange)

    def verifier(self) -> Verifier:
        return Verifier(self.keys)

    def _private(self, identity: str, suffix: str,
                 listed: Ed25519PublicKey | X25519PublicKey) -> PrivateKeyTypes:
        """``identity``'s private key from its file, checked against the roster's public key
        ``listed`` (a key of another kind never matches: its public bytes differ)."""
        path = _private_path(self.directory, identity, suffix)
        try:
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
        except OSError as exc:
            raise ValueError(f"keystore {self.directory}: no private key for '{identity}' "
                             f"({exc.strerror})") from None
        if not isinstance(key, (Ed25519PrivateKey, X25519PrivateKey)) or \
                _raw(key.public_key()) != _raw(listed):
            raise ValueError(f"{path}: private key does not match the roster's '{identity}'")
        return key

    def signer(self, identity: str) -> Signer:
        """The signer for ``identity``; its private key must be in this keystore."""
        check_identity(identity)
        if identity not in self.keys:
            raise ValueError(f"keystore {self.directory}: '{identity}' is not on the roster")
        key = self._private(identity, "", self.keys[identity])
        if not isinstance(key, Ed25519PrivateKey):
            raise ValueError(f"keystore {self.directory}: '{identity}' has no Ed25519 key")
        return Signer(identity, key)

    def peer_macs(self, identity: str) -> PeerMacs | None:
        """``identity``'s MAC keys to the robots; ``None`` when the roster lists no exchange
        key for it (a version-1 keystore, or not a robot)."""
        if identity not in self.exchange:
            return None
        key = self._private(identity, _EXCHANGE_SUFFIX, self.exchange[identity])
        if not isinstance(key, X25519PrivateKey):
            raise ValueError(f"keystore {self.directory}: '{identity}' has no X25519 key")
        return PeerMacs(identity, key, self.exchange)


def keystore_directory(parameter: str) -> str:
    """The keystore a node uses: its ``keystore`` parameter, else ``$GACA_KEYSTORE``, else
    none (``""``: signing off, every message accepted as today)."""
    return parameter or os.environ.get(KEYSTORE_ENV, "")


def body_of(text: str) -> str:
    """The message inside a sealed text, unchecked (what any reader of the topic sees:
    sealing authenticates, it does not hide); a text that is not sealed is its own body."""
    try:
        return _split(text)[3]
    except TrustError:
        return text


class Trust:
    """What a node does with seals: nothing without a keystore, all of it with one.

    Nodes call :meth:`seal` (or, for the robots' states, :meth:`seal_to_robots`) on every
    text they publish and :meth:`open` then :meth:`admit` on every text they receive, so
    authentication is one switch (the ``keystore`` parameter) and no node carries an
    unsealed code path of its own.
    """

    def __init__(self, keystore: Keystore | None = None, identity: str | None = None) -> None:
        self._signer = keystore.signer(identity) if keystore and identity else None
        self._verifier = keystore.verifier() if keystore else None
        self._macs = keystore.peer_macs(identity) if keystore and identity else None
        self._own = f"{_MACED} {identity} " if keystore and identity else None
        #: every robot on the roster: the receivers of a fleet-mode state
        self._robots = tuple(sorted(int(i.split("/", 1)[1]) for i in keystore.keys
                                    if role(i) == "robot")) if keystore else ()

    @classmethod
    def from_parameter(cls, parameter: str, identity: str | None) -> Trust:
        """A node's trust from its ``keystore`` parameter (or ``$GACA_KEYSTORE``)."""
        directory = keystore_directory(parameter)
        return cls(Keystore.load(directory), identity) if directory else cls()

    @property
    def enabled(self) -> bool:
        return self._verifier is not None

    def seal(self, text: str) -> str:
        """``text`` as it goes on the wire: signed when this node has a key."""
        return self._signer.sign(text) if self._signer else text

    def seal_to_robots(self, text: str, robots: Iterable[int]) -> str:
        """``text`` for robots ``robots`` only (states): a tag for each when every one has
        an exchange key, else signed as by :meth:`seal` (a version-1 keystore)."""
        sealed = self._macs.seal(text, robots) if self._macs is not None else None
        return self.seal(text) if sealed is None else sealed

    def seal_to_fleet(self, text: str) -> str:
        """``text`` for every robot on the roster (fleet-mode states: the roster, not a
        world, says who the robots are), as :meth:`seal_to_robots` seals it."""
        return self.seal_to_robots(text, self._robots)

    def sealed_here(self, text: str) -> bool:
        """Whether ``text`` carries this node's own tags: its echo on a shared topic, even
        one older than the echo memory (it has no tag for its sender, so opening it would
        fail as ``no_mac``). A forger gains nothing by it: this node drops the text anyway."""
        return self._own is not None and text.startswith(self._own)

    def insecure_warning(self, who: str) -> str | None:
        """The one warning a node logs at start without a keystore (None with one)."""
        if self.enabled:
            return None
        return (f"{who}: no keystore (keystore parameter or ${KEYSTORE_ENV}): messages are "
                "neither sealed nor checked, so any process on this ROS domain can forge "
                "states, tasks or worlds under any name; create one with 'gaca keystore "
                "create' (docs/trust.md)")

    def open(self, text: str) -> tuple[str | None, str]:
        """(sealing identity, body) of a received text; the identity is ``None`` when
        signing is off. :class:`TrustError` for a text that does not authenticate."""
        if self._verifier is None:
            return None, text
        scheme, by, fields, body = _split(text)
        if scheme == _SIGNED:
            self._verifier.check(by, fields, body)
        elif self._macs is None:
            raise TrustError("no_mac", f"tags of '{by}' but this node holds no exchange key")
        else:
            self._macs.check(by, fields, body)
        return by, body

    def open_as(self, text: str, kind: str) -> str:
        """The body of a received ``kind`` text that any signer of that kind may send
        (tasks, cancels: not bound to a robot id), after :meth:`open` and :meth:`admit`."""
        signer, body = self.open(text)
        self.admit(signer, kind, {})
        return body

    def admit(self, signer: str | None, kind: str, body: Mapping[str, Any]) -> None:
        """Refuse a decoded message whose signer may not send it (see :func:`may_send`)."""
        if self._verifier is not None and (signer is None or not may_send(signer, kind, body)):
            raise TrustError("not_allowed", f"'{signer}' may not send this {kind}")
