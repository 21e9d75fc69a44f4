"""Administration (admin role, see ``_roles.py``): API tokens and the robots' credentials; and
``GET /whoami`` (open), the role of the token a caller presents (the browser page asks it)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING

from fastapi import APIRouter, Path, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from txrobot.services.exceptions import Unavailable

from ._auth import Role, TokenRecord, TokenStore
from ._deps import plane_of, principal_of
from ._errors import ERROR_RESPONSES

if TYPE_CHECKING:
    from txrobot.services.robots import RobotCredentials as CredentialStore

__all__ = [
    "IssuedToken",
    "NewToken",
    "RobotCredential",
    "RobotSecret",
    "TokenInfo",
    "WhoAmI",
    "router",
    "whoami_router",
]

router = APIRouter(prefix="/admin", tags=["admin"], responses=ERROR_RESPONSES)
whoami_router = APIRouter(tags=["auth"], responses=ERROR_RESPONSES)

ROBOT_ID = Path(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="The robot's id.")


class WhoAmI(BaseModel):
    """The presented token's id and role; both null without a valid token."""

    id: str | None
    role: Role | None
    open_reads: bool
    """Whether reads need no token on this gateway."""


class NewToken(BaseModel):
    """A token to create."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"role": "viewer", "label": "hallway display"}]}
    )

    role: Role
    label: str = Field("", max_length=200, pattern=r"^[^\x00-\x1f\x7f]*$", description="What it is for.")


class TokenInfo(BaseModel):
    """A token without its secret."""

    id: str
    role: Role
    label: str
    source: str
    """``environment`` (TXROBOT_TOKEN), ``file`` (TXROBOT_TOKENS), ``generated`` or ``api``."""
    created_at: datetime | None
    """When it was created over the API (RFC 3339, UTC); null for configured tokens."""


class IssuedToken(TokenInfo):
    """A token just created: the secret is shown this once."""

    token: str


class RobotSecret(BaseModel):
    """A robot's secret, as configured on the robot."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"secret": "x" * 32}]})

    secret: str = Field(min_length=16, max_length=256, pattern=r"^[\x21-\x7e]+$")


class RobotCredential(BaseModel):
    """A robot that has a credential; ``secret`` only when it was just issued."""

    robot: str
    secret: str | None = None


class RobotCredentials(BaseModel):
    """Every robot with a credential."""

    robots: list[str]


def _store(request: Request) -> TokenStore:
    return request.app.state.tokens


def _info(record: TokenRecord) -> TokenInfo:
    created = datetime.fromtimestamp(record.created_at, UTC) if record.created_at else None
    return TokenInfo(
        id=record.id, role=record.role, label=record.label, source=record.source, created_at=created
    )


def _credentials(request: Request) -> CredentialStore:
    credentials = getattr(plane_of(request), "credentials", None)
    if credentials is None:
        raise Unavailable("this control plane keeps no robot credentials")
    return credentials


@whoami_router.get("/whoami", response_model=WhoAmI)
async def whoami(request: Request) -> WhoAmI:
    """Which token the caller presented, by its id and role (never 401: a wrong token answers nulls)."""
    principal = principal_of(request)
    open_reads = request.app.state.config.open_reads
    if principal is None:
        return WhoAmI(id=None, role=None, open_reads=open_reads)
    return WhoAmI(id=principal.id, role=principal.role, open_reads=open_reads)


@router.get("/tokens", response_model=list[TokenInfo])
async def list_tokens(request: Request) -> list[TokenInfo]:
    """Every token's id, role and origin; never a secret."""
    return [_info(record) for record in _store(request).list()]


@router.post("/tokens", response_model=IssuedToken, status_code=201)
async def create_token(request: Request, body: NewToken) -> IssuedToken:
    """Create a token with a role; the answer holds the secret, which is not kept (only its hash)."""
    record, secret = _store(request).create(body.role, body.label)
    return IssuedToken(**_info(record).model_dump(), token=secret)


@router.delete("/tokens/{token_id}", response_model=TokenInfo)
async def revoke_token(request: Request, token_id: str) -> TokenInfo:
    """Revoke a token created over the API (409 for configured ones); its open websockets close."""
    return _info(_store(request).revoke(token_id))


@router.get("/robots/credentials", response_model=RobotCredentials)
async def list_credentials(request: Request) -> RobotCredentials:
    """The robots that have a credential (never the secrets)."""
    return RobotCredentials(robots=sorted(_credentials(request).robots()))


@router.post("/robots/{robot}/credentials", response_model=RobotCredential, status_code=201)
async def issue_credential(request: Request, robot: str = ROBOT_ID) -> RobotCredential:
    """Issue a new secret for ``robot`` (replacing any); shown this once, to configure on the robot."""
    return RobotCredential(robot=robot, secret=_credentials(request).issue(robot))


@router.put("/robots/{robot}/credentials", response_model=RobotCredential)
async def configure_credential(request: Request, body: RobotSecret, robot: str = ROBOT_ID) -> RobotCredential:
    """Set ``robot``'s secret to one configured on the robot."""
    _credentials(request).configure(robot, body.secret)
    return RobotCredential(robot=robot)


@router.delete("/robots/{robot}/credentials", status_code=204, response_class=Response)
async def revoke_credential(request: Request, robot: str = ROBOT_ID) -> Response:
    """Revoke ``robot``'s credential (404 if it has none): it can no longer register."""
    _credentials(request).revoke(robot)
    return Response(status_code=204)
