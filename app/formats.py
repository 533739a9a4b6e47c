"""The service's side of the downloads and the plan's JSON form.

The three trajectory formats (json columnar, csv, joint_trajectory) are written by the core,
`planner.export`; this module re-exports them for the app with the plan's JSON form
(API.md's Plan, less what the service adds).
"""

from __future__ import annotations

from planner.export import (  # noqa: F401 -- the app's names for the core's writers
    CHANNELS,
    CHUNK_ROWS,
    DEFAULT_FRAME_ID,
    EFFORTS,
    FORMATS,
    MEDIA_TYPES,
    SUFFIXES,
    HoleEvent,
    Pieces,
    csv_header,
    events_of,
    iter_format,
    plan_request_to_dict,
    plan_result_to_dict,
    plan_to_dict,
    read_csv,
    read_events,
    read_joint_trajectory,
    read_json,
    time_from_start,
    write,
    write_file,
)

_time_from_start = time_from_start
write_trajectory = write_file
