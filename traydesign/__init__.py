"""traydesign: design, compare and deploy swing controllers for a hanging tray."""

__version__ = "0.1.0"
