"""txrobot: an event-driven robotics control system."""

__version__ = "0.1.0"
