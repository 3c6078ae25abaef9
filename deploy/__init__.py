"""Deployment and launching: `snake deploy`, `snake launch` and its process graph, `snake demo`.

Its subpackages: launching (`snake launch`, its process graph, `snake demo`), recording
(record, replay, status, plots), faultlab (`snake faults`) and loopbench (`snake bench
loop|scale`). Only the `snake` entry point imports deploy.
"""
