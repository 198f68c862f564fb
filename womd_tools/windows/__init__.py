"""7-second windows (history + future) cut from a scenario, AV-first, nearest agents next."""

from womd_tools.windows.extract import WindowConfig, Windows, windows_from_scenario

__all__ = ["WindowConfig", "Windows", "windows_from_scenario"]
