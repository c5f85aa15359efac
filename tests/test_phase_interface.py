"""The phase interface as the runner applies it: a phase's record fields and draws reach the record through its
result, the physics check runs after every phase (first when a phase raised), and only an AttemptError makes
an attempt invalid; any other exception propagates out of the runner."""

import subprocess
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rig.episode.context import EpisodeInvalid, EpisodeSpec
from rig.episode.phase import PhaseResult, Unfinished
from rig.episode.phases import place
from rig.episode.record import Draws, RecordFields
from rig.errors import AttemptError
from rig.robot.arm import MotionError

ROOT = Path(__file__).resolve().parents[1]
SPEC = EpisodeSpec(attempt=0, placement="upright", scan_index=0, seed=3, success_ratio_before=0.0)


@dataclass(frozen=True)
class Measured(PhaseResult):
    message: str = "measured"
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return RecordFields(n_candidates=42, robot_pose={"position": [0.0, 0.0, 0.0],
                                                         "orientation": [0.0, 0.0, 0.0, 1.0]})

    def draws(self) -> Draws:
        return Draws(pivot_deg=1.5, grip_force_n=80.0)


def phase(name, run):
    return SimpleNamespace(NAME=name, run=run)


def run_phases(runner, *phases):
    return runner.run_episode(SPEC, phases=(place, *phases), record_streams=False)


def phase_log(ctx):
    return [(name, message) for _, name, message in ctx.recorder.phases]


def test_a_result_gives_the_record_its_fields_and_draws_after_the_phase(can_runner):
    ctx = run_phases(can_runner, phase("measure", lambda ctx: Measured()))
    rec = ctx.record
    assert rec.invalid is None
    assert rec.n_candidates == 42 and rec.robot_pose["orientation"] == [0.0, 0.0, 0.0, 1.0]
    assert list(rec.errors) == ["calibration", "pivot_deg", "grip_force_n"]      # in the order given
    assert rec.placement_tries >= 1 and rec.object_pose is not None              # the place phase's fields


def test_a_record_field_that_does_not_exist_is_a_bug_not_an_invalid_episode(can_runner):
    @dataclass(frozen=True)
    class Bad(PhaseResult):
        message: str = "bad"

        def record_fields(self):
            return {"no_such_field": 1}

    with pytest.raises(TypeError, match="no_such_field"):
        run_phases(can_runner, phase("bad", lambda ctx: Bad()))


def test_a_phase_that_leaves_a_non_finite_state_gets_the_physics_reason_naming_it(can_runner):
    def blow_up(ctx):
        ctx.rig.scene.data.qvel[0] = np.nan
        return Measured()

    ctx = run_phases(can_runner, phase("blow_up", blow_up), phase("after", lambda ctx: Measured("after")))
    rec = ctx.record
    assert rec.invalid == "non-finite state during blow_up"
    assert rec.success is None and rec.stable is None
    names = [n for n, _ in phase_log(ctx)]
    assert names == ["place", "invalid"]           # no line of a phase on a broken state, no later phase
    assert rec.n_candidates == 42                  # what it measured is kept (the episode is invalid)


def test_a_blown_up_simulation_is_reported_rather_than_the_error_it_caused(can_runner):
    def blow_up_and_fail(ctx):
        ctx.rig.scene.data.qvel[0] = np.inf
        raise ValueError("a computation on the broken state")

    ctx = run_phases(can_runner, phase("broken", blow_up_and_fail))
    assert ctx.record.invalid == "non-finite state during broken"


def test_a_programming_error_in_a_phase_propagates_out_of_the_runner(can_runner):
    def bug(ctx):
        raise ValueError("a bug")

    with pytest.raises(ValueError, match="a bug"):
        run_phases(can_runner, phase("buggy", bug))
    # the runner is usable afterwards (its step hooks were removed)
    assert run_phases(can_runner).record.invalid is None


def test_an_attempt_error_makes_the_attempt_invalid_named_by_its_phase(can_runner):
    def refuse(ctx):
        raise AttemptError("the attempt cannot be run")

    ctx = run_phases(can_runner, phase("refuser", refuse))
    assert ctx.record.invalid == "refuser: the attempt cannot be run"
    assert ctx.record.success is None
    assert phase_log(ctx)[-1] == ("invalid", "refuser: the attempt cannot be run")


def test_the_arm_refusing_a_motion_is_an_attempt_error(can_runner):
    assert issubclass(MotionError, AttemptError) and issubclass(EpisodeInvalid, AttemptError)

    def refuse(ctx):
        raise MotionError("straight tcp line to the target is not reachable within the joint limits")

    ctx = run_phases(can_runner, phase("approach", refuse))
    assert ctx.record.invalid == "approach: straight tcp line to the target is not reachable within the joint limits"


def test_a_partial_result_keeps_its_fields_and_logs_its_line_only_when_it_has_one(can_runner):
    def give_up(ctx):
        raise EpisodeInvalid("gave up", partial=Unfinished(fields=RecordFields(n_candidates=7),
                                                           drawn=Draws(pivot_deg=2.0)))

    ctx = run_phases(can_runner, phase("quitter", give_up))
    assert ctx.record.invalid == "gave up"
    assert ctx.record.n_candidates == 7 and ctx.record.errors["pivot_deg"] == 2.0
    assert [n for n, _ in phase_log(ctx)] == ["place", "invalid"]

    def give_up_with_a_line(ctx):
        raise EpisodeInvalid("gave up", partial=Measured("what it saw"))

    ctx = run_phases(can_runner, phase("quitter", give_up_with_a_line))
    assert phase_log(ctx)[-2:] == [("quitter", "what it saw"), ("invalid", "gave up")]
    assert ctx.record.n_candidates == 42


def test_no_phase_writes_the_record_or_checks_the_physics_itself():
    found = subprocess.run(["grep", "-rnE", r"ctx\.record\.|ctx\.errors\[|check_physics|\.record\.[a-z_]+ =",
                            str(ROOT / "rig" / "episode" / "phases")], capture_output=True, text=True)
    assert found.stdout == "", found.stdout


# ----------------------------------------------------------------------------------------- the journal's records


def test_the_journal_gives_typed_records_whose_json_is_the_line(can_runner, tmp_path):
    from rig.campaign.journal import JOURNAL, JournalAppender, read_journal
    from rig.episode.record import EpisodeRecord

    line = can_runner.run(attempt=0, placement="upright", scan_index=0, seed=3, success_ratio_before=0.0)
    with JournalAppender(tmp_path) as j:
        j.append(line)
    before = (tmp_path / JOURNAL).read_bytes()
    (rec,) = read_journal(tmp_path)
    assert isinstance(rec, EpisodeRecord)
    assert rec.episode_id == "diced_tomatoes_can/000" and rec.seed == 3 and rec.invalid == line["invalid"]
    assert rec.to_json() == line                              # the line's values, keys in the same order
    assert list(rec.to_json()) == list(line)
    assert (tmp_path / JOURNAL).read_bytes() == before        # reading leaves the journal as it was


def test_a_record_read_from_a_line_gives_that_line_back_even_with_keys_it_lacks(can_runner):
    from rig.episode.record import EpisodeRecord

    line = can_runner.run(attempt=0, placement="upright", scan_index=0, seed=3, success_ratio_before=0.0)
    older = {k: v for k, v in line.items() if k not in ("camera_pose", "final_object_pose")}   # not in the contract
    rec = EpisodeRecord.from_json(older)
    assert rec.camera_pose is None and rec.to_json() == older
    assert EpisodeRecord.from_json(line).to_json() == line


def test_the_journal_wall_times_are_read_and_a_line_without_one_is_named(can_runner, tmp_path):
    from rig.campaign.journal import JournalAppender, read_journal, wall_times_s
    from rig.errors import InputError

    line = can_runner.run(attempt=0, placement="upright", scan_index=0, seed=3, success_ratio_before=0.0)
    with JournalAppender(tmp_path) as j:
        j.append(line)
        j.append({**line, "episode_id": "diced_tomatoes_can/001", "attempt": 1, "wall_time_s": None})
    first, second = read_journal(tmp_path)
    assert wall_times_s([first], tmp_path) == [line["wall_time_s"]] and line["wall_time_s"] > 0.0
    with pytest.raises(InputError, match="diced_tomatoes_can/001 has no wall_time_s"):
        wall_times_s([first, second], tmp_path)
