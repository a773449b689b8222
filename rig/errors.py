"""Typed errors of the bench's devices: each names the port, and carries the device's own code and text."""

from __future__ import annotations


class DeviceError(Exception):
    """A device ended or refused what the controller asked. `port` names it; `last_exchange`
    holds the last request and reply seen on that port; `reason` is the message without either,
    for an error that wraps this one and names them itself."""

    def __init__(self, message: str, *, port: str = "?", last_exchange: str = "") -> None:
        self.port = port
        self.reason = message
        self.last_exchange = last_exchange
        detail = f" (last exchange: {last_exchange})" if last_exchange else ""
        super().__init__(f"{port}: {message}{detail}")


class DeviceTimeout(DeviceError):
    """No (complete) reply within the read timeout."""


class PortLost(DeviceError):
    """The port vanished or could not be opened."""


class ProtocolError(DeviceError):
    """A reply arrived that does not parse as the device's protocol."""


class DeviceReportedError(DeviceError):
    """The device answered with its own error; `code` and `text` are the device's."""

    def __init__(self, message: str, *, code: str | int, text: str, port: str = "?", last_exchange: str = "") -> None:
        self.code = code
        self.text = text
        super().__init__(message, port=port, last_exchange=last_exchange)


class SafetyLimitError(DeviceError):
    """A command was refused before it left the driver because it breaks a safety limit."""


class HoldingLineFault(DeviceError):
    """The holding line's pump is lost, or raised an alarm that does not clear: the oocyte's
    hold can no longer be trusted. `port` names the pump."""


class RunInterrupted(BaseException):
    """SIGINT or SIGTERM asked the run to stop: the rig goes to its safe state and the session is closed as interrupted."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name
