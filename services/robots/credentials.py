"""Per-robot secrets of the robot port: issued, configured, revoked, verified; never stored in plain.

A robot node proves who it is with its secret in ``registerRobot`` (or
``authenticate``). The store keeps, per robot, a random salt and
HMAC-SHA256(salt, secret) and compares with :func:`hmac.compare_digest`.
The hash is fast on purpose (it runs on every registration), so secrets
must be long and random: :meth:`RobotCredentials.issue` makes 256-bit ones,
and :meth:`~RobotCredentials.configure` refuses anything shorter than
:data:`MIN_SECRET_LENGTH` characters.

Where they live:

* ``path`` (``$TXROBOT_STATE_DIR/robot-secrets.json`` for ``txrobot up``):
  loaded at start, rewritten atomically (mode 0600) on every change;
* ``TXROBOT_ROBOT_SECRETS``: the path of an operator's JSON file
  ``{"robot": "secret", ...}``, read at start and kept in memory only (it
  wins over the state file for the robots it names; edit the file and
  restart to change them).

``python -m txrobot.services.robots.credentials loomo-1 loomo-2`` prints a
fresh ``{robot: secret}`` file for the operator.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

from txrobot.services._ids import check_id
from txrobot.services.exceptions import InvalidArgument, UnknownRobot

__all__ = ["MIN_SECRET_LENGTH", "SECRETS_ENV", "STATE_FILE", "RobotCredentials"]

#: The state file's name in the state directory.
STATE_FILE = "robot-secrets.json"
#: The environment variable naming an operator's ``{robot: secret}`` JSON file.
SECRETS_ENV = "TXROBOT_ROBOT_SECRETS"
#: Shortest secret accepted by :meth:`RobotCredentials.configure`.
MIN_SECRET_LENGTH = 16
_SALT_BYTES = 16
#: Compared against when a robot has no secret, so a miss costs what a hit costs.
_NO_SALT = bytes(_SALT_BYTES)


def _digest(salt: bytes, secret: str) -> bytes:
    return hmac.new(salt, secret.encode("utf-8", "surrogatepass"), hashlib.sha256).digest()


class RobotCredentials:
    """Robot id -> salted hash of its secret; ``path`` persists them (``None``: memory only)."""

    def __init__(self, path: Path | None = None, *, fixed: Mapping[str, str] | None = None) -> None:
        self.path = path
        self._hashes: dict[str, tuple[bytes, bytes]] = self._load(path) if path is not None else {}
        for robot, secret in (fixed or {}).items():
            self._hashes[robot] = self._hash(robot, secret)

    @classmethod
    def from_environment(
        cls, state_dir: Path | None = None, environ: Mapping[str, str] | None = None
    ) -> RobotCredentials:
        """The store in ``state_dir`` (``None``: memory only) plus the file named by TXROBOT_ROBOT_SECRETS."""
        environ = os.environ if environ is None else environ
        fixed = _read_secrets_file(Path(environ[SECRETS_ENV])) if environ.get(SECRETS_ENV) else {}
        return cls(state_dir / STATE_FILE if state_dir is not None else None, fixed=fixed)

    def issue(self, robot: str, *, persist: bool = True) -> str:
        """A new random secret for ``robot``, replacing any old one (``persist=False``: memory only)."""
        secret = secrets.token_urlsafe(32)
        self._hashes[robot] = self._hash(robot, secret)
        if persist:
            self._save()
        return secret

    def configure(self, robot: str, secret: str) -> None:
        """Set ``robot``'s secret (at least :data:`MIN_SECRET_LENGTH` characters)."""
        self._hashes[robot] = self._hash(robot, secret)
        self._save()

    def revoke(self, robot: str) -> None:
        """Forget ``robot``'s secret; :class:`UnknownRobot` if it has none."""
        if self._hashes.pop(robot, None) is None:
            raise UnknownRobot(f"robot {robot!r} has no secret", robot=robot)
        self._save()

    def robots(self) -> list[str]:
        """The robots that have a secret, sorted."""
        return sorted(self._hashes)

    def verify(self, robot: str, secret: object) -> bool:
        """Whether ``secret`` is ``robot``'s secret (constant time in the secret)."""
        salt, expected = self._hashes.get(robot, (_NO_SALT, b""))
        if not isinstance(secret, str):
            return False
        return hmac.compare_digest(_digest(salt, secret), expected) and bool(expected)

    # -- internals -------------------------------------------------------

    @staticmethod
    def _hash(robot: str, secret: str) -> tuple[bytes, bytes]:
        check_id(robot, "robot", topic_safe=True)
        if not isinstance(secret, str) or len(secret) < MIN_SECRET_LENGTH:
            raise InvalidArgument(
                f"the secret of {robot!r} must be a string of at least {MIN_SECRET_LENGTH} characters",
                robot=robot,
            )
        salt = secrets.token_bytes(_SALT_BYTES)
        return salt, _digest(salt, secret)

    @staticmethod
    def _load(path: Path) -> dict[str, tuple[bytes, bytes]]:
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise InvalidArgument(f"cannot read the robot secrets in {path}: {exc}", path=str(path)) from exc
        try:
            return {
                robot: (bytes.fromhex(entry["salt"]), bytes.fromhex(entry["sha256"]))
                for robot, entry in data["robots"].items()
            }
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise InvalidArgument(f"malformed robot secrets file {path}: {exc!r}", path=str(path)) from exc

    def _save(self) -> None:
        if self.path is None:
            return
        robots = {robot: {"salt": s.hex(), "sha256": d.hex()} for robot, (s, d) in self._hashes.items()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, temporary = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")
        try:
            with os.fdopen(fd, "w") as out:  # mkstemp creates it 0600
                json.dump({"version": 1, "robots": robots}, out, indent=1, sort_keys=True)
                out.flush()
                os.fsync(out.fileno())
            os.replace(temporary, self.path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise


def _read_secrets_file(path: Path) -> dict[str, str]:
    """An operator's ``{robot: secret}`` file."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidArgument(f"cannot read {SECRETS_ENV} file {path}: {exc}", path=str(path)) from exc
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise InvalidArgument(f"{SECRETS_ENV} file {path} must be a JSON object of strings", path=str(path))
    return data


def new_secrets_file(robots: list[str]) -> str:
    """A ``{robot: secret}`` JSON document with a fresh secret for each robot."""
    for robot in robots:
        check_id(robot, "robot", topic_safe=True)
    return json.dumps({robot: secrets.token_urlsafe(32) for robot in robots}, indent=1)


if __name__ == "__main__":
    print(new_secrets_file(sys.argv[1:]))
