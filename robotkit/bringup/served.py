"""A served twin built from any twin URL, its calibration record applied as a board's is.

:class:`~robotkit.devices.server.DeviceServer` hands every record a host writes to the twin
(``install_calibration``), which applies it where the firmware does: the pendulum's encoder
offset on the raw count before the virtual MCU derives the speed, the arm ADC, the servos'
trims and direction, the IMU offsets. So a twin built with a unit's calibration errors
(``twin://...?calibration_seed=N``) reads true only once it has been calibrated.
:func:`open_calibrating_server` builds that twin from a full twin URL, query included, which
:func:`~robotkit.devices.server.open_server` (preset names only) does not.
"""

from __future__ import annotations

from typing import Any

from robotkit.devices import make_device
from robotkit.devices.server import DeviceServer, open_server
from robotkit.robots import get_robot


def open_calibrating_server(
    robot: str, twin_url: str = "twin", **server_options: Any
) -> tuple[DeviceServer, str]:
    """A :class:`DeviceServer` for ``robot``'s twin named by ``twin_url`` (any twin
    URL ``make_device`` takes, query included) and where it listens. ``server_options`` are
    :func:`~robotkit.devices.server.open_server`'s (``mqtt_url``, ``serial_path``,
    ``lockstep``, ``stream_period_s``, ``encoder_mount_offset_counts``, ``broker_wait_s``)."""
    twin = make_device(get_robot(robot), twin_url)  # a bad URL fails before a port opens
    try:
        stock, where = open_server(robot, twin_url="twin://ideal", **server_options)
    except BaseException:
        twin.close()
        raise
    stock.twin.close()  # open_server builds its twin from a preset name only
    try:
        server = DeviceServer(
            twin,
            stock.transport,
            lockstep=stock.lockstep,
            stream_period_s=stock.stream_period_s,
            encoder_mount_offset_counts=stock.encoder_mount_offset_counts,
        )
    except BaseException:
        stock.transport.close()
        twin.close()
        raise
    return server, where
