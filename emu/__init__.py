"""dr-emu: emulation testbed for hierarchical demand-response power control networks."""

__version__ = "0.2.0"
