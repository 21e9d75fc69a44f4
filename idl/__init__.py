"""The Thrift IDL, loaded with thriftpy2 at import time.

``idl/txrobot.thrift`` is the single source of the shared domain types; no
generated code is checked in. ``txrobot_thrift`` is the loaded module: its
structs are what robot nodes exchange over the wire, and
:mod:`txrobot.shared.models` derives the pydantic models from them.
"""

from __future__ import annotations

from pathlib import Path

import thriftpy2

__all__ = ["IDL_PATH", "txrobot_thrift"]

IDL_PATH: Path = Path(__file__).with_name("txrobot.thrift")

txrobot_thrift = thriftpy2.load(str(IDL_PATH), module_name="txrobot_thrift")
