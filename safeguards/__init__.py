"""The server's defences: what keeps it answering whatever arrives, and honest about its scores.

* ``server_guard``: message-size limits, lenient UTF-8, undecodable packets, the origin check.
* (the telemetry's field and image limits are part of its format: ``formats.telemetry_limits``)
* ``write_errors``: snapshot and recording write failures logged once per kind.
* ``ground_truth_check``: a ground truth that does not fit the world being driven.
"""
