"""Central's saved state: the file's round trip, staleness, unsafe files; resuming in the core."""

from __future__ import annotations

import dataclasses
import os

import pytest

from fusion_svc.central.state_file import SavedState, load_state, save_state, state_path

S = SavedState(t_mono=100.0, setpoint_mm=695.0, track_mm=695.5, u_mA=123.4, controller="lqi")


def test_a_fresh_state_round_trips_and_a_stale_one_is_refused(tmp_path):
    p = state_path(tmp_path)
    save_state(p, S)
    assert os.stat(p).st_mode & 0o777 == 0o600
    assert load_state(p, now=105.0, max_age_s=10.0) == (S, "")
    stale, why = load_state(p, now=111.0, max_age_s=10.0)
    assert stale is None and "written 11.0 s ago, not within 10 s: stale" in why
    ahead, why = load_state(p, now=99.0, max_age_s=10.0)  # stamped in the future
    assert ahead is None and "stale" in why
    with_gain = SavedState(100.0, 695.0, 695.0, 123.4, "lqi", model_gain=0.31, model_id="ab12")
    save_state(p, with_gain)
    assert load_state(p, now=105.0, max_age_s=10.0) == (with_gain, "")
    # a file of a central before the gain was saved: no gain, resumed all the same
    p.write_text(
        '{"t_mono": 100, "setpoint_mm": 695, "track_mm": null, "u_mA": 1, "controller": "lqi"}'
    )
    old, why = load_state(p, now=105.0, max_age_s=10.0)
    assert why == "" and old.model_gain is None and old.model_id == ""


@pytest.mark.parametrize(
    "spoil,match",
    [
        (lambda p: p.unlink(), "no saved state"),
        (lambda p: p.write_text("{not json"), "not a valid state"),
        (
            lambda p: p.write_text(
                '{"t_mono": 100, "setpoint_mm": "NaN", "u_mA": 1, "controller": "lqi"}'
            ),
            "not finite",
        ),
        (lambda p: os.chmod(p, 0o666), "writable by others"),
    ],
    ids=["missing", "garbage", "nan", "world-writable"],
)
def test_an_unusable_state_file_is_not_resumed_from(tmp_path, spoil, match):
    p = state_path(tmp_path)
    save_state(p, S)
    spoil(p)
    state, why = load_state(p, now=101.0, max_age_s=10.0)
    assert state is None and match in why


def test_a_symlink_or_a_foreign_owner_is_refused(tmp_path):
    real = tmp_path / "elsewhere.json"
    save_state(real, S)
    p = state_path(tmp_path)
    p.symlink_to(real)
    state, why = load_state(p, now=101.0, max_age_s=10.0)
    assert state is None and "not a regular file" in why
    if os.geteuid() != 0:
        pytest.skip("chown to another user needs root (the check itself ran above)")
    p.unlink()
    save_state(p, S)
    os.chown(p, 65534, 65534)
    state, why = load_state(p, now=101.0, max_age_s=10.0)
    assert state is None and "owned by uid 65534" in why


def test_the_core_resumes_the_set_point_and_starts_from_the_applied_current(track):
    from fusion_svc.central.build import build_core
    from fusion_svc.config import Config
    from fusion_svc.errors import SetpointRefused

    core = build_core(Config(), ref_script="0:-10")  # a script that must not replay
    core.resume(695.0, u0_mA=120.0)
    for s in ("xbox360", "kinect_v2"):
        core.add(track(s, 9.99, (702.0, 0.0), seq=0))  # the head sank to 702 meanwhile
    tick = core.tick(10.0)
    assert tick.ref_mm == pytest.approx(695.0)  # not 702 (re-latched), not 692 (the script)
    assert tick.u_mA == pytest.approx(120.0, abs=5.0)  # no jump from the applied current
    with pytest.raises(SetpointRefused, match="saved set-point 600 mm is outside"):
        build_core(Config()).resume(600.0, u0_mA=None)


@pytest.mark.parametrize(
    "applied,u0",
    [(87.0, 87.0), (None, 0.0), (float("nan"), 0.0)],
    ids=["actuator-frame", "no-frame", "nan"],
)
def test_the_keeper_starts_from_the_actuators_frame_or_from_closed_valves(
    tmp_path, track, applied, u0
):
    """With no (usable) frame from the actuator, the valves are taken as closed — its
    watchdog closed them while central was down — never as the last command saved (123.4)."""
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    now = time.monotonic()
    save_state(state_path(tmp_path), SavedState(now - 1.0, 695.0, 695.0, 123.4, "lqi"))
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="lqi")
    core = build_core(Config())
    keeper.resume(core, now, applied_mA=lambda: applied)
    assert f"starting from {u0:.1f} mA" in keeper.resumed
    for s in ("xbox360", "kinect_v2"):
        core.add(track(s, 9.99, (695.0, 0.0), seq=0))
    assert core.tick(10.0).u_mA == pytest.approx(u0, abs=5.0)


@pytest.mark.skipif(os.geteuid() != 0, reason="dropping to another user needs root")
def test_the_ownership_check_holds_for_an_unprivileged_user():
    """Run as an unprivileged user (a forked child drops to uid 65534, as CI runs as root):
    root's state file is someone else's, refused; the user's own file is accepted."""
    import json
    import shutil
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp(prefix="fusion-svc-state-"))  # under /tmp: reachable by all
    try:
        os.chmod(d, 0o777)
        theirs = d / "root.json"
        save_state(theirs, S)
        os.chmod(theirs, 0o644)  # readable, so only the owner check can refuse it
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: unprivileged from here on
            try:
                os.setgid(65534)
                os.setuid(65534)
                mine = d / "mine.json"
                save_state(mine, S)
                out = [os.geteuid()] + [
                    load_state(p, now=101.0, max_age_s=10.0)[1] for p in (theirs, mine)
                ]
            except BaseException as exc:  # report it: the parent fails with it
                out = [-1, repr(exc), ""]
            os.write(w, json.dumps(out).encode())
            os._exit(0)
        os.close(w)
        os.waitpid(pid, 0)
        uid, why_theirs, why_mine = json.loads(os.read(r, 65536).decode())
        os.close(r)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    assert uid == 65534, why_theirs
    assert "owned by uid 0, not this user (65534): refused" in why_theirs
    assert why_mine == ""


def _saved_with_gain(
    tmp_path, gain: float, model_id: str | None = None, speed: float | None = None
) -> None:
    import time

    from fusion_svc.model import PUBLISHED

    mid = PUBLISHED.fingerprint() if model_id is None else model_id
    state = SavedState(time.monotonic() - 1.0, 695.0, 695.0, 100.0, "lqi", gain, mid, speed)
    save_state(state_path(tmp_path), state)


def test_the_keeper_resumes_the_gain_a_refit_adopted(tmp_path):
    """A central killed after its refit adopted a gain comes back on that gain (not the
    model's, which would make the next move on a 0.3× plant 3× too small); it saves it on."""
    import json
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    _saved_with_gain(tmp_path, 0.31)
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="lqi")
    core = build_core(Config())
    assert core.model_gain() == 1.0
    keeper.resume(core, time.monotonic(), applied_mA=lambda: 100.0)
    assert core.model_gain() == 0.31
    assert "the refitted model gain ×0.31" in keeper.resumed
    # designed on it: the price of current scaled by the gain's square (build.lqi_design)
    weights = core.refit_state().controller.weights
    assert weights["r_u_mA2"] == pytest.approx(Config().central.lqi_r_u_mA2 * 0.31**2)
    tick = None
    for k in range(3):
        tick = core.tick(10.0 + 0.048 * k)
    keeper.save(time.monotonic(), dataclasses.replace(tick, mode="track"), core)
    saved = json.loads(state_path(tmp_path).read_text())
    assert saved["model_gain"] == 0.31 and saved["model_id"] == core.model_id()
    assert saved["model_speed"] == 1.0
    # and a speed the refit adopted (a slower plant): resumed with its gain
    _saved_with_gain(tmp_path, 1.0, speed=2.0)
    core = build_core(Config())
    keeper.resume(core, time.monotonic(), applied_mA=lambda: 100.0)
    assert (core.model_gain(), core.model_speed()) == (1.0, 2.0)
    assert "the refitted model gain ×1.00, speed ×2" in keeper.resumed


@pytest.mark.parametrize(
    "gain,model_id,words",
    [
        (0.31, "0123456789abcdef", "it was fitted on another model"),
        (50.0, None, "a model gain of 50.0, outside 0.1..10"),
    ],
    ids=["another-model", "out-of-range"],
)
def test_a_gain_for_another_model_or_out_of_range_is_not_resumed(tmp_path, gain, model_id, words):
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    _saved_with_gain(tmp_path, gain, model_id)
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="lqi")
    core = build_core(Config())
    keeper.resume(core, time.monotonic(), applied_mA=lambda: 100.0)
    assert core.model_gain() == 1.0
    assert "set-point 695 mm" in keeper.resumed  # the rest of the state is resumed
    assert f"the saved model gain ×{gain:.2f}, speed ×1 not resumed ({words}" in keeper.resumed


@pytest.mark.parametrize(
    "fields,why",
    [
        ('"model_gain": -3.0', "model_gain -3.0 is not a number > 0"),
        ('"model_gain": "2.0"', "model_gain '2.0' is not a number > 0"),
        ('"model_gain": true', "model_gain True is not a number > 0"),
        ('"model_speed": 0', "model_speed 0 is not a number > 0"),
        ('"model_speed": [2]', "model_speed [2] is not a number > 0"),
        ('"model_gain": 2.0, "model_id": 7', "model_id 7 is not a string"),
    ],
    ids=["negative", "string", "bool", "zero-speed", "list", "id"],
)
def test_a_bad_model_field_drops_only_the_refit_figures(tmp_path, fields, why):
    """A saved gain or speed that is not a number > 0 is not resumed, and says why; the
    set-point and the rest of the state are (checked by removing the field checks: the bad
    values then reach the controller or raise)."""
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    now = time.monotonic()
    p = state_path(tmp_path)
    p.write_text(
        f'{{"t_mono": {now - 1.0}, "setpoint_mm": 695, "track_mm": 695, "u_mA": 100,'
        f' "controller": "lqi", {fields}}}'
    )
    os.chmod(p, 0o600)
    state, no = load_state(p, now=now, max_age_s=10.0)
    assert no == "" and state.model_gain is None and state.model_speed is None
    assert state.model_refused == why
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="lqi")
    core = build_core(Config())
    keeper.resume(core, now, applied_mA=lambda: 100.0)
    assert "set-point 695 mm" in keeper.resumed
    assert f"the saved model not resumed (the file's {why})" in keeper.resumed
    assert (core.model_gain(), core.model_speed()) == (1.0, 1.0)


def test_paper_lqg_resumes_no_gain_and_saves_none(tmp_path):
    """A file from an lqi central with a refitted gain, resumed by a central running
    paper-lqg (which does not refit): the set-point resumed, the gain not, and why; it saves
    no gain of its own (no fingerprint: checked by removing that rule)."""
    import json
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    _saved_with_gain(tmp_path, 0.31)
    cfg = Config()
    cfg = dataclasses.replace(cfg, central=dataclasses.replace(cfg.central, controller="paper-lqg"))
    core = build_core(cfg)
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="paper-lqg")
    keeper.resume(core, time.monotonic(), applied_mA=lambda: 100.0)
    assert "set-point 695 mm" in keeper.resumed
    assert "not resumed (the controller in charge does not refit" in keeper.resumed
    tick = None
    for k in range(3):
        tick = core.tick(10.0 + 0.048 * k)
    keeper.save(time.monotonic(), dataclasses.replace(tick, mode="track"), core)
    saved = json.loads(state_path(tmp_path).read_text())
    assert saved["model_gain"] is None and saved["model_speed"] is None
    assert saved["model_id"] == ""


def test_a_gain_without_its_models_fingerprint_is_not_saved(tmp_path, monkeypatch):
    """Under a commissioning check the refit's gain is known but not the model it is
    relative to (the check adapts it): no gain is saved then (checked by removing the rule)."""
    import json
    import time

    from fusion_svc.central.build import build_core
    from fusion_svc.central.state_file import StateKeeper
    from fusion_svc.config import Config

    core = build_core(Config())
    monkeypatch.setattr(core, "model_gain", lambda: 0.5)
    monkeypatch.setattr(core, "model_speed", lambda: 2.0)
    monkeypatch.setattr(core, "model_id", lambda: None)
    tick = None
    for k in range(3):
        tick = core.tick(10.0 + 0.048 * k)
    keeper = StateKeeper(tmp_path, max_age_s=10.0, controller="lqi")
    keeper.save(time.monotonic(), dataclasses.replace(tick, mode="track"), core)
    saved = json.loads(state_path(tmp_path).read_text())
    assert (saved["model_gain"], saved["model_speed"], saved["model_id"]) == (None, None, "")
