"""The SAPIENT protobuf binding (``sapient-proto``, the ``[sapient]`` extra), imported in one
place so that a missing binding is one clear line, not a traceback."""

from __future__ import annotations

from geometry.errors import InputError

try:
    from google.protobuf.descriptor import FieldDescriptor
    from sapient_msg.bsi_flex_335_v2_0 import (
        detection_report_pb2,
        location_pb2,
        sapient_message_pb2,
        velocity_pb2,
    )
except ImportError as err:  # the extra is not installed
    raise InputError(
        f"SAPIENT output needs the [sapient] extra: pip install 'swarmtrack[sapient]' ({err.name} is missing)"
    ) from None

SapientMessage = sapient_message_pb2.SapientMessage
DetectionReport = detection_report_pb2.DetectionReport

__all__ = ["DetectionReport", "FieldDescriptor", "SapientMessage", "location_pb2", "velocity_pb2"]
