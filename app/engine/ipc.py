"""Engine IPC: newline-delimited JSON over a Unix-domain socket (protocol version 1).

This module is the public face; the pieces live in ``ipc_protocol`` (message format,
validation, errors), ``ipc_server`` (``IpcServer``, in the engine process) and
``ipc_client`` (``IpcClient``, in the TUI and CLI). See ``ipc_protocol`` for the messages.
"""

from app.engine.ipc_client import IpcClient
from app.engine.ipc_protocol import (
    MAX_LINE_BYTES,
    MAX_SOCKET_PATH_BYTES,
    PROTOCOL_VERSION,
    SERVER_COMMANDS,
    CommandError,
    EngineError,
    EngineTimeout,
    EngineUnavailable,
    IpcError,
    Message,
    ProtocolError,
)
from app.engine.ipc_server import Handler, IpcServer, SocketInUse

__all__ = [
    "MAX_LINE_BYTES",
    "MAX_SOCKET_PATH_BYTES",
    "PROTOCOL_VERSION",
    "SERVER_COMMANDS",
    "CommandError",
    "EngineError",
    "EngineTimeout",
    "EngineUnavailable",
    "Handler",
    "IpcClient",
    "IpcError",
    "IpcServer",
    "Message",
    "ProtocolError",
    "SocketInUse",
]
