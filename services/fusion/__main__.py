"""Run the fusion service as its own process (``--config FILE``, ``--worker ID``)."""

from navpatch.runtime import main_from_argv

main_from_argv("fusion")
