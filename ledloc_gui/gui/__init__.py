"""The desktop application: PySide6 and pyqtgraph only. Talks to core/hardware through plain objects."""
