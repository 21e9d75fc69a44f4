"""Async Python client of the txrobot API."""
