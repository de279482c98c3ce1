"""``make bench``'s request time by size (gomp_ros.tools.bench_sizes), on one class at a small size: a real pool."""

from __future__ import annotations

import re

from gomp_ros.tools.bench_sizes import columns, run_sizes


def test_a_size_row_has_the_median_time_and_the_answer_of_its_requests() -> None:
    rows = run_sizes("dev", (6,), repeat=2, workers=2, only="tilted_camera")
    assert [r["class"] for r in rows] == ["tilted_camera"]
    (r,) = rows
    assert set(r) == set(columns((6,)))
    assert 0.0 < float(r["6 t"]) < 10.0
    # the chosen motion and its candidate, the same in both requests (the answer does not depend on the timing)
    m = re.fullmatch(r"(\d+\.\d{3}) s #(\d+)", r["6 answer"])
    assert m is not None, r["6 answer"]
    assert 0.3 < float(m.group(1)) < 6.0 and 0 <= int(m.group(2)) < 6
