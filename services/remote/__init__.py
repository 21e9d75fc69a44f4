"""Services across processes: an RPC layer over the bus's request/reply, typed proxies, a remote plane.

:class:`RpcServer` serves an object's async methods on ``rpc.<service>.<method>`` (arguments and
results as JSON, validated against the service's Protocol in :mod:`.api`); the ``Remote*`` proxies
call them; a service error crosses as the same class (:func:`encode_error` and
:func:`decode_error`, also the evaluation workers' error form). :class:`PlaneServers` serves a control
plane, :class:`RemotePlane` stands for one in another process (docs/architecture.md, "Services
across processes"); :class:`RemoteBackend` is a language model whose generation the
``txrobot serve llm`` workers share (:class:`BackendServer`).
"""

from .api import (
    LEADING_TOPIC,
    SERVICES,
    ChatApi,
    GenerationApi,
    LanguageApi,
    ParametersApi,
    PlaneReadsApi,
    ResourcesApi,
    RobotsApi,
    TransactionsApi,
    TriggersApi,
)
from .backend import GENERATION, LLM_GROUP, BackendServer, RemoteBackend
from .error_wire import decode_error, encode_error
from .exceptions import BadRemoteCall, RemoteFailure, ServiceUnreachable
from .plane import PlaneServers, RemotePlane, ServedPlane
from .proxy import (
    DEFAULT_TIMEOUT,
    LONG_TIMEOUT,
    RemoteChat,
    RemoteLanguage,
    RemoteParameters,
    RemotePlaneReads,
    RemoteResources,
    RemoteRobots,
    RemoteService,
    RemoteTransactions,
    RemoteTriggers,
    SlowRemoteService,
)
from .server import RpcServer

__all__ = [
    "DEFAULT_TIMEOUT",
    "GENERATION",
    "LLM_GROUP",
    "LONG_TIMEOUT",
    "LEADING_TOPIC",
    "SERVICES",
    "BackendServer",
    "BadRemoteCall",
    "ChatApi",
    "GenerationApi",
    "LanguageApi",
    "ParametersApi",
    "PlaneReadsApi",
    "PlaneServers",
    "RemoteBackend",
    "RemoteChat",
    "RemoteFailure",
    "RemoteLanguage",
    "RemoteParameters",
    "RemotePlane",
    "RemotePlaneReads",
    "RemoteResources",
    "RemoteRobots",
    "RemoteService",
    "RemoteTransactions",
    "RemoteTriggers",
    "ResourcesApi",
    "RobotsApi",
    "RpcServer",
    "ServedPlane",
    "ServiceUnreachable",
    "SlowRemoteService",
    "TransactionsApi",
    "TriggersApi",
    "decode_error",
    "encode_error",
]
