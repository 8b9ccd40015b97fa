"""Which transport a bridge runs (--transport): the serial one, or the ROS 2 one, whose
cyclonedds is imported only when it is asked for (a robot on the serial transport, or a Pi with
no cyclonedds wheel for its Python, runs without it)."""

from __future__ import annotations

import os

from fgrl_deploy.odometry import BURGER_WHEELS, WAFFLE_WHEELS
from fgrl_deploy.transports import SerialTransport


class MissingDependency(RuntimeError):
    """A transport whose library is not installed on this computer."""


def make_transport(args):
    if args.transport == "serial":
        wheels = BURGER_WHEELS if args.model == "burger" else WAFFLE_WHEELS
        return SerialTransport(
            args.lidar_port,
            args.opencr_port,
            lidar=args.lidar,
            lidar_checksum=args.lidar_checksum == "check",
            wheels=wheels,
        )
    domain = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    namespace = args.robot if args.namespace is None else args.namespace
    # Imported here, not at the top: cyclonedds is the ROS 2 transport's alone (the module doc).
    try:
        from fgrl_deploy.ros2_transport import Ros2Transport
    except ImportError as exc:
        said = f"the ROS 2 transport needs cyclonedds, which is not installed here ({exc}): "
        raise MissingDependency(said + "pip install cyclonedds, or use --transport serial") from None
    return Ros2Transport(namespace, domain_id=domain, cmd_vel="stamped" if args.stamped else args.cmd_vel)
