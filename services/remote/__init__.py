"""Services across processes: an RPC layer over the bus's request/reply, typed proxies, a remote plane.

:class:`RpcServer` serves an object's async methods on ``rpc.<service>.<method>`` (arguments and
results as JSON, validated against the service's Protocol in :mod:`.api`); the ``Remote*`` proxies
call them; a service error crosses as the same class (:func:`encode_error` and
:func:`decode_error`, also the evaluation workers' error form). :class:`PlaneServers` serves a control
plane, :class:`RemotePlane` stands for one in another process (docs/architecture.md, "Services
across processes").
"""

from .api import SERVICES, ParametersApi, PlaneReadsApi, ResourcesApi, TransactionsApi, TriggersApi
from .error_wire import decode_error, encode_error
from .exceptions import BadRemoteCall, RemoteFailure, ServiceUnreachable
from .plane import PlaneServers, RemotePlane, ServedPlane
from .proxy import (
    DEFAULT_TIMEOUT,
    RemoteParameters,
    RemotePlaneReads,
    RemoteResources,
    RemoteService,
    RemoteTransactions,
    RemoteTriggers,
)
from .server import RpcServer

__all__ = [
    "DEFAULT_TIMEOUT",
    "SERVICES",
    "BadRemoteCall",
    "ParametersApi",
    "PlaneReadsApi",
    "PlaneServers",
    "RemoteFailure",
    "RemoteParameters",
    "RemotePlane",
    "RemotePlaneReads",
    "RemoteResources",
    "RemoteService",
    "RemoteTransactions",
    "RemoteTriggers",
    "ResourcesApi",
    "RpcServer",
    "ServedPlane",
    "ServiceUnreachable",
    "TransactionsApi",
    "TriggersApi",
    "decode_error",
    "encode_error",
]
