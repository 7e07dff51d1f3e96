"""The operator's web console: a JSON API over the store, the session's operator channel and its
run control, and one static page (`rapid console`, `rapid demo --console`)."""

from rapid.hmi.operator import WebOperator
from rapid.hmi.server import ConsoleServer

__all__ = ["ConsoleServer", "WebOperator"]
