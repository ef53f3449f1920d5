"""Firmware-like logic of each box: appliances, home-gateways, relays and controllers."""

import radio  # noqa: F401  (first: its DREMU_PURE switch covers the modules of devices too)
