"""quadload: a quadrotor with a cable-suspended payload as swappable FMI 2.0
co-simulation parts, wired by SSP system structures."""

__version__ = "0.1.0"
