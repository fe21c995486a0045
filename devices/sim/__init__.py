"""Simulated bench: devices that speak the real protocols (Modbus TCP/RTU, scale text
protocol over a pty) with physics from ``control/`` and configurable fault injection."""
