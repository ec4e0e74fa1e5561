"""Deprecated: the controllers' shared plumbing moved to ``controllers.base`` (``finish`` is now
``unbatch``); this module re-exports it for one release."""

from __future__ import annotations

from typing import Any

from controllers import base as _base
from corridor_env.deprecation import register, warn_renamed

_NAMES = {"PolicyInfo": "PolicyInfo", "POLICY_INFO_KEYS": "POLICY_INFO_KEYS", "as_batch": "as_batch",
          "policy_info": "policy_info", "finish": "unbatch"}
for _old, _new in _NAMES.items():
    register("controllers._api", _old, f"controllers.base.{_new}")


def __getattr__(name: str) -> Any:
    if name not in _NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warn_renamed("controllers._api", name, f"controllers.base.{_NAMES[name]}")
    return getattr(_base, _NAMES[name])
