"""The Zenoh bus layer: session config, typed publish/subscribe/query, service lifecycle."""

from services.bus.config import DEFAULT_CONNECT, BusConfig
from services.bus.lifecycle import Service, run_service
from services.bus.typed import Bus, Invalid, decode

__all__ = ["BusConfig", "DEFAULT_CONNECT", "Bus", "Invalid", "decode", "Service", "run_service"]
