"""The host's reference profile: a tuning cycle's reference points in one pass (ReferenceProfile.ahead)
are those of the array form the replay and the plots use, to the bit, and the drive's plant's."""

import numpy as np
import pytest

from hil.config import CONFIG_DIR, load_section
from hil.host.timing import reference_profile
from hil.models.reference import reference_at

SCENARIOS = sorted(p.stem for p in (CONFIG_DIR / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("name", SCENARIOS)
def test_ahead_is_the_array_form_to_the_bit(name):
    ref = reference_profile(load_section("scenario", name)[0])
    rng = np.random.default_rng(7)
    dt, step = 5e-6, 2.5e-5
    # every tuning instant of a 3 s run, instants just before and on each breakpoint, and random ones
    ends = [*range(10, 600_000, 1000), *(round(t / dt) + d for t in ref.times for d in (-4001, -1, 0, 1)),
            *rng.integers(0, 700_000, 200).tolist()]
    for end in ends:
        t0 = end * dt
        for n in (1, 200, 1000):
            want = ref(t0 + np.arange(n) * step)
            assert np.array_equal(ref.ahead(t0, step, n), want), (name, end, n)


def test_ahead_before_the_first_time_and_past_the_last():
    ref = reference_profile({"reference": {"times_s": [0.5, 1.0], "speeds_rad_s": [10.0, 20.0]}})
    got = ref.ahead(0.0, 0.25, 7)   # t = 0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5
    assert got.tolist() == [10.0, 10.0, 10.0, 10.0, 20.0, 20.0, 20.0]
    assert got.tolist() == ref(np.arange(7) * 0.25).tolist()


def test_the_host_and_the_drive_read_the_same_reference():
    s = load_section("scenario", "doc")[0]
    ref = reference_profile(s)
    t0, step, n = 0.99, 2.5e-5, 1200   # across the step at 1 s
    host = ref.ahead(t0, step, n)
    drive = [reference_at(t0 + k * step, ref.times, ref.speeds) for k in range(n)]
    assert host.tolist() == drive
    assert host[0] == 150.0 and host[-1] == 100.0
