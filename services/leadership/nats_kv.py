"""The leader lease in a NATS JetStream key-value bucket (compare-and-set on the key's revision).

The bucket ``<prefix>_leader_<name>`` keeps one key, ``leader``, with the holder; its TTL is the
lease period, so a lease nobody renews disappears by itself. Taking the lease is ``create`` (only
if the key is absent) or, once the revision a standby sees has not changed for a whole period, an
``update`` conditioned on that revision; renewing is an ``update`` conditioned on the revision of
the holder's last write. The term is the revision of the write that took the lease: JetStream
sequence numbers only rise, so terms do too (as long as the bucket's stream is kept).
"""

from __future__ import annotations

import contextlib
import json
import re
from typing import Any

import nats
import nats.errors
import nats.js.errors
from nats.aio.client import Client
from nats.js.kv import KeyValue

from txrobot.shared.clock import Clock

from .base import LeaderLease
from .exceptions import LeadershipError

__all__ = ["NatsKvLease"]

_KEY = "leader"
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class NatsKvLease(LeaderLease):
    """A contender for the lease ``name`` over a NATS connection (``client``); see :meth:`connect`."""

    def __init__(
        self,
        client: Client,
        name: str,
        holder: str,
        *,
        period: float,
        prefix: str = "txrobot",
        clock: Clock | None = None,
        owns_client: bool = False,
    ) -> None:
        super().__init__(name, holder, period=period, clock=clock)
        for what, value in (("name", name), ("prefix", prefix)):
            if not _NAME.match(value):
                raise ValueError(f"a lease {what} is letters, digits, '_' and '-', got {value!r}")
        self.bucket = f"{prefix}_leader_{name}"
        self._nc = client
        self._owns_client = owns_client
        self._kv: KeyValue | None = None
        self._revision = 0
        self._seen: tuple[int, float] | None = None  # a standby's view: (revision, when first seen)

    @classmethod
    async def connect(
        cls, url: str, name: str, holder: str, *, period: float, prefix: str = "txrobot", **kwargs: Any
    ) -> NatsKvLease:
        """A contender on a connection of its own to ``url`` (closed by :meth:`close`)."""
        try:
            client = await nats.connect(url, name=f"txrobot-leader-{holder}", reconnect_time_wait=0.2)
        except (OSError, nats.errors.Error, TimeoutError) as exc:
            raise LeadershipError(f"cannot connect to NATS at {url}: {exc!r}", name=name) from exc
        return cls(client, name, holder, period=period, prefix=prefix, owns_client=True, **kwargs)

    async def close(self) -> None:
        await super().close()
        if self._owns_client:
            with contextlib.suppress(Exception):
                await self._nc.close()

    async def _bucket(self) -> KeyValue:
        if self._kv is not None:
            return self._kv
        js = self._nc.jetstream()
        try:
            kv = await js.key_value(self.bucket)
        except nats.js.errors.BucketNotFoundError:
            kv = await js.create_key_value(bucket=self.bucket, ttl=self.period, history=1)
        ttl = (await kv.status()).ttl
        if ttl is not None and abs(ttl - self.period) > 1e-3:
            raise LeadershipError(
                f"the bucket {self.bucket!r} was made for a lease period of {ttl} s, not {self.period} s",
                name=self.name,
                bucket=self.bucket,
            )
        self._kv = kv
        return kv

    def _value(self, term: int | None) -> bytes:
        return json.dumps({"holder": self.holder, "term": term}).encode()

    async def _try_acquire(self) -> int | None:
        kv = await self._bucket()
        try:
            entry = await kv.get(_KEY)
        except nats.js.errors.KeyNotFoundError:  # absent, expired or released
            entry = None
        try:
            if entry is None:
                revision = await kv.create(_KEY, self._value(None))
            elif self._unrenewed_for_a_period(entry.revision):
                revision = await kv.update(_KEY, self._value(None), last=entry.revision)
            else:
                return None
        except nats.js.errors.KeyWrongLastSequenceError:  # another contender was quicker
            return None
        self._revision = revision
        self._seen = None
        return revision

    def _unrenewed_for_a_period(self, revision: int) -> bool:
        now = self.clock.now()
        if self._seen is None or self._seen[0] != revision:
            self._seen = (revision, now)  # the holder wrote since: it is alive
            return False
        return now - self._seen[1] >= self.period

    async def _try_renew(self, term: int) -> bool:
        kv = await self._bucket()
        try:
            self._revision = await kv.update(_KEY, self._value(term), last=self._revision)
        except nats.js.errors.KeyWrongLastSequenceError:
            return False
        return True

    async def _give_up(self, term: int) -> None:
        kv = await self._bucket()
        with contextlib.suppress(nats.js.errors.KeyWrongLastSequenceError):  # taken over meanwhile
            await kv.delete(_KEY, last=self._revision)
