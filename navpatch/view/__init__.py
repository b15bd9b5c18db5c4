"""A live Rerun view of the pipeline (``navpatch view``, ``--rerun FILE.rrd`` of a run).

``layout`` names every entity path, colour and the blueprint; ``log`` turns each pipeline
message into Rerun archetypes (no I/O); ``sink`` is the one stateful logger that a bus feeds
(Zenoh or in-process) on a recording stream of its own; ``zenoh_view`` joins a running graph;
``cli`` is the command. Only this package imports ``rerun`` (the ``view`` extra), and only when
a view is asked for: ``navpatch --help`` and the services never load it.
"""
