"""Test-only fault (test_bridge_exit.py): with REEMC_TEST_STUCK_WRITER_CLOSE=1 on PYTHONPATH,
deleting a Cyclone DataWriter blocks forever, as `dds_writer_close` did in issue 15.1 (waiting
on a condition variable for a garbage-collector thread that never signals)."""

import os
import threading

if os.environ.get("REEMC_TEST_STUCK_WRITER_CLOSE") == "1":
    import cyclonedds.core
    import cyclonedds.pub

    _orig = cyclonedds.core.Entity._delete

    def _delete(self: object, ref: int) -> None:
        if isinstance(self, cyclonedds.pub.DataWriter):
            threading.Event().wait()  # never set
        _orig(self, ref)

    cyclonedds.core.Entity._delete = _delete  # type: ignore[method-assign]
