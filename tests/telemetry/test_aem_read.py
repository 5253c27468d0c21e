"""The CCSDS AEM reader: the quaternion's meaning, versions 1.0/2.0, segments, time scales, leap
seconds, and the standard's negative cases (each one line naming file, line and key)."""

import re

import numpy as np
import pytest
from aem_cases import Q_IS_90Z, C, line_of, message, put, segment, v1, v2_90z
from scipy.spatial.transform import Rotation

from orbcal.attitude.quaternion import rotate
from orbcal.errors import DatasetError
from orbcal.telemetry.aem import read_aem

US = 1e-6  # s


def same_attitude(q, q_ref, tol=1e-15):
    """|q · q_ref| = 1 for every row (q and -q are the same attitude)."""
    dots = np.abs(np.asarray(q) @ np.asarray(q_ref))
    np.testing.assert_allclose(dots, 1.0, atol=tol)


def rejects(path, *fragments, **kw) -> str:
    with pytest.raises(DatasetError) as info:
        read_aem(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg, msg
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return msg


# --- what the quaternion means ------------------------------------------------------------------

def test_v2_quaternion_is_q_IS_scalar_last(tmp_path):
    d = read_aem(put(tmp_path, v2_90z()), epoch="2024-01-01T00:00:00")
    assert d.version == "2.0" and len(d.t) == 2
    same_attitude(d.q_IS, Q_IS_90Z)
    # oracle 1: S is I turned +90° about z, so S's x axis is I's y axis (v_I = q_IS ⊗ v_S ⊗ q_IS*)
    np.testing.assert_allclose(rotate(d.q_IS[0], [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    # oracle 2: scipy reads the file's (Q1, Q2, Q3, QC) order as its (x, y, z, w) = C_IS
    C_IS = Rotation.from_quat([0.0, 0.0, C, C]).as_matrix()
    np.testing.assert_allclose(C_IS @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert d.tracker_frame.tolist() == ["STARTRACKER_1"] * 2
    assert d.segments[0].ref_frame_a == "EME2000" and d.segments[0].columns == ("Q1", "Q2", "Q3", "QC")
    assert d.header["ORIGINATOR"] == "ORBCAL TESTS" and d.header["COMMENT"] == ("hand-made for orbcal's tests",)
    assert d.segments[0].comments == ("the tracker head of the test",)


@pytest.mark.parametrize("qtype, direction, numbers", [
    ("FIRST", "A2B", f"{C!r} 0 0 {C!r}"),
    ("LAST", "A2B", f"0 0 {C!r} {C!r}"),
    ("FIRST", "B2A", f"{C!r} 0 0 {-C!r}"),  # the rotation from B to A: the conjugate
    ("LAST", "B2A", f"0 0 {-C!r} {C!r}"),
    ("LAST", "B2A", f"0 0 {C!r} {-C!r}"),  # and its other sign
])
def test_v1_scalar_first_or_last_a2b_or_b2a_give_the_same_q_IS(tmp_path, qtype, direction, numbers):
    d = read_aem(put(tmp_path, v1(qtype, direction, numbers)), epoch="2024-01-01T00:00:00")
    assert d.version == "1.0"
    assert d.segments[0].scalar_first == (qtype == "FIRST") and d.segments[0].attitude_dir == direction
    same_attitude(d.q_IS, Q_IS_90Z)


def test_tracker_as_frame_a_gives_the_conjugate(tmp_path):
    """A2B with A the tracker and B inertial holds q_SI: the reader returns q_IS."""
    text = message("2.0", segment([("2024-01-01T00:00:00", f"0 0 {-C!r} {C!r}")], a="STARTRACKER_1", b="ICRF"))
    d = read_aem(put(tmp_path, text), epoch="2024-01-01T00:00:00")
    assert not d.segments[0].a_is_inertial and d.segments[0].tracker_frame == "STARTRACKER_1"
    same_attitude(d.q_IS, Q_IS_90Z)


def test_a_general_attitude_against_scipy(tmp_path):
    rng = np.random.default_rng(3)
    q_IS = Rotation.random(5, random_state=rng).as_quat(scalar_first=True)
    rows = [(f"2024-01-01T00:00:0{k}", " ".join(repr(float(x)) for x in (*q[1:], q[0]))) for k, q in enumerate(q_IS)]
    d = read_aem(put(tmp_path, message("2.0", segment(rows))), epoch="2024-01-01T00:00:00")
    np.testing.assert_array_equal(d.q_IS, q_IS)
    v_S = rng.normal(size=3)
    np.testing.assert_allclose(rotate(d.q_IS, v_S), Rotation.from_quat(q_IS, scalar_first=True).apply(v_S),
                               atol=1e-14)


def test_an_orekit_v1_example_maps_as_orekit_does(tmp_path):
    """Orekit's AEM v1 examples (QUATERNION_TYPE = LAST, A2B, EME2000 → SC_BODY_1) are read by
    Orekit as Rotation(QC, Q1, Q2, Q3), its frame transform from A to B, i.e. q_AB = q_IS."""
    text = v1("LAST", "A2B", "0.56748 0.03146 0.45689 0.68427", b="SC_BODY_1")
    d = read_aem(put(tmp_path, text), epoch="2024-01-01T00:00:00")
    np.testing.assert_array_equal(d.q_IS[0], [0.68427, 0.56748, 0.03146, 0.45689])


# --- structure ----------------------------------------------------------------------------------

def test_several_segments_with_comments_and_a_shared_boundary_epoch(tmp_path):
    s1 = segment([("2024-01-01T00:00:00", f"0 0 {C!r} {C!r}"), ("2024-01-01T00:00:10", f"0 0 {C!r} {C!r}")])
    s2 = segment([("2024-01-01T00:00:10", "0 0 0 1"), ("2024-001T00:00:20.25Z", "0 0 0 1")],
                 b="STARTRACKER_2")
    text = message("2.0", s1, "COMMENT between segments\n", s2)
    d = read_aem(put(tmp_path, text), epoch="2024-01-01T00:00:00")
    np.testing.assert_allclose(d.t, [0.0, 10.0, 10.0, 20.25], atol=US)
    assert d.segment.tolist() == [0, 0, 1, 1] and [s.number for s in d.segments] == [1, 2]
    assert d.tracker_frame.tolist() == ["STARTRACKER_1"] * 2 + ["STARTRACKER_2"] * 2
    assert d.lines.tolist() == [line_of(text, "00:00:00 0"), line_of(text, "00:00:10 0 0 0.7"),
                                line_of(text, "00:00:10 0 0 0 1"), line_of(text, "20.25Z 0")]
    same_attitude(d.q_IS[2:], [1.0, 0.0, 0.0, 0.0])


def test_crlf_lines_blank_lines_and_lower_case_values(tmp_path):
    text = v2_90z().replace("TIME_SYSTEM = UTC", "TIME_SYSTEM = utc").replace("\n", "\r\n\r\n")
    d = read_aem(put(tmp_path, text), epoch="2024-01-01T00:00:00")
    np.testing.assert_allclose(d.t, [0.0, 1.5], atol=US)


# --- time scales and leap seconds ---------------------------------------------------------------

def test_a_leap_second_inside_the_data(tmp_path):
    epochs = ("2016-12-31T23:59:59.5", "2016-12-31T23:59:60.0", "2016-12-31T23:59:60.5", "2017-01-01T00:00:00",
              "2017-001T00:00:01")
    d = read_aem(put(tmp_path, v2_90z(epochs)), epoch="2016-12-31T23:59:59")
    np.testing.assert_allclose(d.t, [0.5, 1.0, 1.5, 2.0, 3.0], atol=US)
    # TAI − UTC is 37 s from 2017-01-01 (36 s before): the same instants against a TAI epoch
    d = read_aem(put(tmp_path, v2_90z(epochs)), epoch="2017-01-01T00:00:37", time_system="TAI")
    np.testing.assert_allclose(d.t, [-1.5, -1.0, -0.5, 0.0, 1.0], atol=US)


@pytest.mark.parametrize("ts, tag", [("TAI", "2020-01-01T00:00:37"), ("TT", "2020-01-01T00:01:09.184"),
                                     ("GPS", "2020-01-01T00:00:18"), ("UTC", "2020-01-01T00:00:00")])
def test_the_same_instant_on_every_time_system(tmp_path, ts, tag):
    """2020-01-01T00:00:00 UTC: TAI − UTC = 37 s, TT − TAI = 32.184 s, TAI − GPS = 19 s."""
    d = read_aem(put(tmp_path, v2_90z((tag,), ts=ts)), epoch="2020-01-01T00:00:00", time_system="UTC")
    assert d.segments[0].time_system == ts
    assert d.t[0] == 0.0  # whole seconds, and the fraction from its own digits: exact


def test_utc_of_the_1960s_follows_the_iers_drift_formula(tmp_path):
    """Before 1972 TAI − UTC drifted: 3.6401300 s + (MJD − 38761) × 0.001296 s from 1965-03-01 to
    1965-07-01 (IERS, Bulletin C / tai-utc.dat), so a UTC day then lasted 86400.001296 SI s."""
    d = read_aem(put(tmp_path, v2_90z(("1965-06-01T00:00:00", "1965-06-02T00:00:00"))), epoch="1965-06-01T00:00:00")
    assert d.t[1] == pytest.approx(86400.0 + 0.001296, abs=1e-9)
    tai_minus_utc = 3.6401300 + (38912 - 38761) * 0.001296  # 1965-06-01 is MJD 38912
    d = read_aem(put(tmp_path, v2_90z(("1965-06-01T00:00:00",))), epoch="1965-06-01T00:00:00", time_system="TAI")
    assert d.t[0] == pytest.approx(tai_minus_utc, abs=1e-9)


@pytest.mark.parametrize("ts, t_expected", [("TT", -32.184), ("GPS", 19.0), ("TAI", 0.0)])
def test_one_label_on_two_scales(tmp_path, ts, t_expected):
    """A label on TT is 32.184 s before the same label on TAI; on GPS 19 s after."""
    d = read_aem(put(tmp_path, v2_90z(("2030-06-01T12:00:00",), ts=ts)), epoch="2030-06-01T12:00:00",
                 time_system="TAI")
    assert d.t[0] == pytest.approx(t_expected, abs=US)


def test_the_default_epoch_is_j2000s_label(tmp_path):
    d = read_aem(put(tmp_path, v2_90z(("2000-01-01T12:00:00", "2000-01-01T12:01:00"))))
    np.testing.assert_allclose(d.t, [0.0, 60.0], atol=US)
    assert d.epoch == "2000-01-01T12:00:00" and d.time_system == "UTC"


# --- the standard's negative cases: one line naming file, line and key ------------------------

def test_v2_with_quaternion_type_first_is_inconsistent(tmp_path):
    text = v2_90z().replace("ATTITUDE_TYPE = QUATERNION\n", "ATTITUDE_TYPE = QUATERNION\nQUATERNION_TYPE = FIRST\n")
    n = line_of(text, "QUATERNION_TYPE")
    rejects(put(tmp_path, text), f"star.aem line {n} (segment 1): key 'QUATERNION_TYPE' = FIRST is inconsistent "
            "with CCSDS_AEM_VERS 2.0")


def test_v2_with_attitude_dir_b2a_is_inconsistent(tmp_path):
    text = v2_90z(extra="ATTITUDE_DIR = B2A\n")
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, 'ATTITUDE_DIR')} (segment 1): key 'ATTITUDE_DIR' "
            "= B2A is inconsistent")


def test_v2_tolerates_the_redundant_a2b_and_last(tmp_path):
    text = v2_90z(extra="ATTITUDE_DIR = A2B\n").replace("ATTITUDE_TYPE = QUATERNION\n",
                                                         "ATTITUDE_TYPE = QUATERNION\nQUATERNION_TYPE = LAST\n")
    same_attitude(read_aem(put(tmp_path, text), epoch="2024-01-01T00:00:00").q_IS, Q_IS_90Z)


@pytest.mark.parametrize("where", ["before DATA_START", "after DATA_STOP", "in the header"])
def test_a_data_line_outside_data_start_stop(tmp_path, where):
    text = v2_90z()
    row = f"2024-01-01T00:00:05 0 0 {C!r} {C!r}"
    anchor = {"before DATA_START": "DATA_START", "after DATA_STOP": None, "in the header": "META_START"}[where]
    text = text + row + "\n" if anchor is None else text.replace(anchor, row + "\n" + anchor, 1)
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, '00:00:05')}: a data line outside "
            "DATA_START/DATA_STOP")


@pytest.mark.parametrize("key", ["OBJECT_NAME", "OBJECT_ID", "REF_FRAME_A", "REF_FRAME_B", "TIME_SYSTEM",
                                 "START_TIME", "STOP_TIME", "ATTITUDE_TYPE"])
def test_a_missing_mandatory_metadata_key(tmp_path, key):
    text = re.sub(rf"^{key} = .*\n", "", v2_90z(), flags=re.M)
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, 'META_STOP')} (segment 1): missing mandatory key "
            f"{key!r}")


@pytest.mark.parametrize("key", ["ATTITUDE_DIR", "QUATERNION_TYPE"])
def test_a_missing_v1_key(tmp_path, key):
    text = re.sub(rf"^{key} = .*\n", "", v1("FIRST", "A2B", f"{C!r} 0 0 {C!r}"), flags=re.M)
    rejects(put(tmp_path, text), f"line {line_of(text, 'META_STOP')} (segment 1): missing mandatory key {key!r}")


@pytest.mark.parametrize("key", ["CREATION_DATE", "ORIGINATOR"])
def test_a_missing_header_key(tmp_path, key):
    text = re.sub(rf"^{key} = .*\n", "", v2_90z(), flags=re.M)
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, 'META_START')}: missing mandatory header key {key!r}")


def test_an_unknown_time_system(tmp_path):
    text = v2_90z(ts="UT1")
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, 'TIME_SYSTEM')} (segment 1): key 'TIME_SYSTEM' is "
            "'UT1', expected UTC, TAI, TT or GPS")


@pytest.mark.parametrize("bad, field", [("abc", "Q2"), ("nan", "Q2"), ("1_0", "Q2"), ("0x1", "Q2")])
def test_a_non_numeric_field(tmp_path, bad, field):
    text = v2_90z().replace(f"0 0 {C!r} {C!r}", f"0 {bad} {C!r} {C!r}", 1)
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, bad)} (segment 1): field {field} is {bad!r}, "
            "expected a number")


def test_a_short_data_line(tmp_path):
    text = v2_90z().replace(f"0 0 {C!r} {C!r}", f"0 0 {C!r}", 1)
    rejects(put(tmp_path, text), "(segment 1): 4 fields, expected 5 (epoch Q1 Q2 Q3 QC")


@pytest.mark.parametrize("epochs, bad", [
    (("2024-01-01T00:00:02", "2024-01-01T00:00:01"), "00:00:01"),
    (("2024-01-01T00:00:01", "2024-01-01T00:00:01"), None),
])
def test_epochs_out_of_order(tmp_path, epochs, bad):
    text = v2_90z(epochs)
    n = line_of(text, f"{epochs[1]} 0") if bad else line_of(text, "DATA_STOP") - 1
    rejects(put(tmp_path, text), f"star.aem line {n} (segment 1): epoch {epochs[1]!r} is not after the epoch on line "
            f"{n - 1}", "epochs must increase")


def test_a_segment_that_starts_before_the_previous_ends(tmp_path):
    q = f"0 0 {C!r} {C!r}"
    text = message("2.0", segment([("2024-01-01T00:00:00", q), ("2024-01-01T00:00:10", q)]),
                   segment([("2024-01-01T00:00:09", q)]))
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, '00:00:09 0')} (segment 2): epoch", "must increase")


def test_another_attitude_type_is_refused_naming_the_segment(tmp_path):
    q = f"0 0 {C!r} {C!r}"
    text = message("2.0", segment([("2024-01-01T00:00:00", q)]),
                   segment([("2024-01-01T00:00:05", "10 20 30")], att="EULER_ANGLE"))
    rejects(put(tmp_path, text), f"star.aem line {line_of(text, 'EULER_ANGLE')} (segment 2): key 'ATTITUDE_TYPE' is "
            "'EULER_ANGLE', expected QUATERNION")


@pytest.mark.parametrize("old, new, fragments", [
    ("CCSDS_AEM_VERS = 2.0", "CCSDS_AEM_VERS = 3.0", ("line 1: key 'CCSDS_AEM_VERS' is '3.0', expected 1.0 or 2.0",)),
    ("CCSDS_AEM_VERS = 2.0", "CCSDS_OEM_VERS = 2.0", ("line 1: expected 'CCSDS_AEM_VERS = 1.0' or '2.0' first",)),
    ("CENTER_NAME = EARTH", "CENTRE_NAME = EARTH", ("unknown metadata key 'CENTRE_NAME' in segment 1",)),
    ("CENTER_NAME = EARTH", "OBJECT_NAME = AGAIN", ("key 'OBJECT_NAME' given twice (first on line",)),
    ("CENTER_NAME = EARTH", "CENTER_NAME =", ("key 'CENTER_NAME' has no value",)),
    ("ORIGINATOR = ORBCAL TESTS", "ORIGINATOR = X\nMESSAGE_KIND = Y", ("unknown header key 'MESSAGE_KIND'",)),
    ("REF_FRAME_A = EME2000", "REF_FRAME_A = LVLH", ("key 'REF_FRAME_A' is 'LVLH', expected an inertial frame",)),
    ("REF_FRAME_B = STARTRACKER_1", "REF_FRAME_B = GCRF", ("key 'REF_FRAME_B' is 'GCRF', expected the tracker",)),
    ("START_TIME = 2024-01-01T00:00:00", "START_TIME = yesterday", ("key 'START_TIME' is 'yesterday'",)),
    ("DATA_STOP\n", "", ("missing DATA_STOP of segment 1",)),
    ("META_STOP\n", "", ("META_STOP", "DATA_START")),
    ("2024-01-01T00:00:01.5 0", "2024-01-01T00:00:60.5 0", ("': second 60 outside a leap",)),
    ("2024-01-01T00:00:01.5 0", "2024-02-30T00:00:01.5 0", ("day out of range for its month",)),
    ("2024-01-01T00:00:01.5 0", "2024-1-01T00:00:01.5 0", ("epoch '2024-1-01T00:00:01.5' is not a CCSDS time tag",)),
])
def test_other_malformed_messages(tmp_path, old, new, fragments):
    text = v2_90z()
    assert old in text
    rejects(put(tmp_path, text.replace(old, new, 1)), "star.aem", *fragments)


def test_a_time_system_that_changes_between_segments(tmp_path):
    q = f"0 0 {C!r} {C!r}"
    text = message("2.0", segment([("2024-01-01T00:00:00", q)]), segment([("2024-01-01T00:01:00", q)], ts="TAI"))
    rejects(put(tmp_path, text), "(segment 2): key 'TIME_SYSTEM' is TAI, expected UTC as in segment 1")


@pytest.mark.parametrize("content, fragment", [
    (b"", "the file is empty"), (b"\n\n  \n", "the file is empty"), (b"t,q0,q1,q2,q3\n0,1,0,0,0\n", "expected"),
    (b"PAR1\x00\x00\x01", "binary bytes"), (b"CCSDS_AEM_VERS = 2.0\n\xff\xfe", "not UTF-8"),
    (b"CCSDS_AEM_VERS = 2.0\nCREATION_DATE = 2024-01-01T00:00:00\nORIGINATOR = X\n", "no segment"),
])
def test_not_an_aem(tmp_path, content, fragment):
    path = tmp_path / "star.aem"
    path.write_bytes(content)
    rejects(path, "star.aem", fragment)


def test_a_bad_epoch_or_time_system_argument(tmp_path):
    path = put(tmp_path, v2_90z())
    rejects(path, "star.aem: time_system 'UT1'", time_system="UT1")
    rejects(path, "star.aem: epoch 'noon'", epoch="noon")
    rejects(path, "UTC is not defined before 1960", epoch="1950-01-01T00:00:00")
