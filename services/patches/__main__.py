"""Run the patches service as its own process (``--config FILE``, ``--worker ID``)."""

from navpatch.cli import run_service_from_argv

run_service_from_argv("patches")
