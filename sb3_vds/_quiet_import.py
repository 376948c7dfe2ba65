"""Import gymnasium-robotics without the notice it prints on stderr (a library import should print nothing).

gymnasium-robotics 1.4.2 prints a notice about its Adroit envs at import, through farama_notifications; that
one notice is held back while sb3_vds imports it (sb3_vds does not use the Adroit envs).
"""

try:
    from farama_notifications import notifications
except ImportError:
    notifications = {}

_held = notifications.pop("gymnasium_robotics", None)
try:
    import gymnasium_robotics  # noqa: F401
finally:
    if _held is not None:
        notifications["gymnasium_robotics"] = _held
