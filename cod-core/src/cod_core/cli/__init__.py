"""The ``cod`` command line (click + rich)."""
