"""Resource service: robots' resources, heartbeats and leases."""

from .service import Leadership, ResourceConfig, ResourceService

__all__ = ["Leadership", "ResourceConfig", "ResourceService"]
