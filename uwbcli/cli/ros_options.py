"""The ``--ros-*`` options of every command that reads range logs (convert, info, localize, calibrate, bench):
how a ROS bag's messages map to ranges (docs/ros.md). One decorator adds them and runs the command with them
in effect (:func:`uwbcli.io.rosbag_read.ros_options`); a log that is no ROS bag ignores them."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import click

from uwbcli.cli.common import finite
from uwbcli.errors import UwbError

# --ros-tag, --ros-time, --ros-window by default: RosReadOptions' own (tests/cli/test_main.py checks they agree)
DEFAULTS = ("T0", "header", 0.05)


def _topic_maps(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> dict[str, Any]:
    if not values:
        return {}
    from uwbcli.io.rosbag_read import parse_topic_map

    maps: dict[str, Any] = {}
    for spec in values:
        try:
            topic, topic_map = parse_topic_map(spec)
        except ValueError as err:
            raise click.BadParameter(str(err), ctx, param) from None
        maps[topic] = topic_map
    return maps


def ros_read_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add ``--ros-topic``, ``--ros-tag``, ``--ros-time``, ``--ros-window`` to a click command."""

    @click.option("--ros-topic", "ros_topics", multiple=True, callback=_topic_maps,
                  metavar="TOPIC[:KEY=VALUE,...]",
                  help="ROS bags: read this topic (repeatable; then only the named topics), its fields as "
                       "range=FIELD, anchor=FIELD, tag=FIELD or tag=@ID, time=header|log, items=LIST "
                       "(default: every topic of a known type, docs/ros.md).")
    @click.option("--ros-tag", default=DEFAULTS[0], show_default=True, metavar="ID",
                  help="ROS bags: the tag of messages that name none (sensor_msgs/Range); topic:N = the topic "
                       "name's N-th part (/T1/range_A0 with topic:1: T1).")
    @click.option("--ros-time", type=click.Choice(["header", "log"]), default=DEFAULTS[1], show_default=True,
                  help="ROS bags: an epoch's time, the header stamp or the bag's log (receive) time.")
    @click.option("--ros-window", type=finite(0.0, 60.0), default=DEFAULTS[2], show_default=True, metavar="S",
                  help="ROS bags: single ranges of one tag within S seconds (each anchor once) form one epoch.")
    @functools.wraps(command)
    def wrapper(*args: Any, ros_topics: dict[str, Any], ros_tag: str, ros_time: str, ros_window: float,
                **kwargs: Any) -> Any:
        if not ros_topics and (ros_tag, ros_time, ros_window) == DEFAULTS:  # the reader's own defaults: nothing to
            return command(*args, **kwargs)  # put in effect (nor to load the bags' reader for, on a CSV log)
        from uwbcli.io.epoch_fields import check_tag
        from uwbcli.io.rosbag_read import RosReadOptions, is_topic_part, ros_options

        try:
            tag = ros_tag if is_topic_part(ros_tag) else check_tag(ros_tag, None, None)
        except UwbError as err:  # a bad option value: a usage error (exit 2)
            raise click.BadParameter(err.message, param_hint="--ros-tag") from None
        options = RosReadOptions(topics=ros_topics, tag=tag, time=ros_time, window_s=ros_window)
        with ros_options(options):
            return command(*args, **kwargs)

    return wrapper
