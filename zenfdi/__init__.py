"""zenfdi: decentralized observer-based FDI for multi-robot teams, emulated over Zenoh.

Robots are numbered 1..N everywhere a user sees them (configs, outputs, logs); arrays inside the
core are indexed 0..N-1.
"""

__version__ = "0.1.0"
