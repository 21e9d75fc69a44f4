"""Resource service: robots' resources, heartbeats and leases."""

from .service import ResourceConfig, ResourceService

__all__ = ["ResourceConfig", "ResourceService"]
