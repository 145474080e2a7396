"""CLI commands of this subsystem (registered by grabtwin.cli)."""


def register(subparsers) -> None:
    """Add this subsystem's commands to the ``grabtwin`` parser."""
