"""The paper's Tables 2-5 (``cosim/paper.py``) from a summary the test writes itself: no simulation runs,
and every expected line below is written out by hand from the values in this file and the paper's.

Each test names, in its docstring, the wrong versions of the code it is there to catch.
"""

from __future__ import annotations

from cosim.paper import _observer_table, _orderings, _table, agreement, tables_markdown

# Scenario 1 only, plus its noise-free rerun. Our RMSE against the paper's (Tables 2 and 4), chosen so that
# the ratio ours / paper's is exact in floating point where it sits on a bound:
#   PD z 0.0453 / 0.0151 = 3 (a bound), PD psi 0.4963 / 0.1418 = 3.5, PID z 0.00249 / 0.0083 = 0.3,
#   PID psi 0.0988 / 0.2964 = 1/3 (a bound), RPD z 0.0027 / 0.0027 = 1, RPD psi missing,
#   BS z 0.0136 / 0.0136 = 1, BS psi 1.0266 / 0.3422 = 3, RBS z 0.0136 / 0.0034 = 4, RBS psi 1.6458 / 0.5486 = 3;
#   scenario 2's PD yaw alone (its depth missing), 1.
# BS and RBS tie in depth (0.0136 both). INT (Table 3) for PD and RPD, chatter (Table 3b) for PD. The observer
# (Table 5): scenario 1 with and without noise, scenario 3 without noise only.
OBSERVER = {"converge": {"z": 1.234, "psi": 2.0}, "converge_events": {"z": 3.456, "psi": 9.0},
            "events": {"z": 2, "psi": 1}, "rms": {"z": 0.01234, "psi": 0.5}, "max": {"z": 0.1, "psi": 2.25},
            "outside": {"z": 0.126, "psi": None}}
QUIET = {"converge": {"z": 0.5, "psi": None}, "converge_events": {"z": 0.0, "psi": None},
         "events": {"z": 1, "psi": 0}, "rms": {"z": 0.001, "psi": None}, "max": {"z": 0.002, "psi": None},
         "outside": {"z": 0.0, "psi": 1.0}}
SUMMARY = {
    "s1_nominal": {
        "PD": {"rmse": {"z": 0.0453, "psi": 0.4963}, "int": {"z": 3221.4, "psi": 414.6},
               "chatter": {"z": 1.23456, "psi": 0.5}},
        "PID": {"rmse": {"z": 0.00249, "psi": 0.0988}},
        "RPD": {"rmse": {"z": 0.0027}, "int": {"z": 3000.0, "psi": 300.0}, "observer": OBSERVER},
        "BS": {"rmse": {"z": 0.0136, "psi": 1.0266}},
        "RBS": {"rmse": {"z": 0.0136, "psi": 1.6458}},
    },
    "s1_nominal_noise_free": {"RPD": {"observer": QUIET}},
    "s2_parametric": {"PD": {"rmse": {"psi": 2.1718}}},
    "s3_payload_noise_free": {"RPD": {"observer": QUIET}},
}
SCENARIOS = ["s1_nominal", "s2_parametric", "s3_payload", "s4_pushes"]

AGREEMENT = ["7 of 10 RMSE entries of Tables 2 and 4 are within a factor of 3 of the paper's; outside: "
             "s1_nominal PD psi (3.5x), s1_nominal PID z (0.3x), s1_nominal RBS z (4x).", ""]
TABLE2 = [
    "### Table 2: RMSE, PD, PID and RPD", "", "(z in m, psi in deg)", "",
    "| case | PD z ours | PD z paper | PD psi ours | PD psi paper | PID z ours | PID z paper | PID psi ours | "
    "PID psi paper | RPD z ours | RPD z paper | RPD psi ours | RPD psi paper |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    "| 1 (s1_nominal) | 0.0453 | 0.0151 | 0.4963 | 0.1418 | 0.0025 | 0.0083 | 0.0988 | 0.2964 | 0.0027 | 0.0027 "
    "| – | 0.2062 |",
    "| 2 (s2_parametric) | – | 0.0613 | 2.1718 | 2.1718 | – | 0.0319 | – | 0.2747 | – | 0.0173 | – | 0.0479 |",
    "| 3 (s3_payload) | – | 0.0074 | – | 1.0053 | – | 0.0058 | – | 0.3607 | – | 0.0068 | – | 0.1003 |",
    "| 4 (s4_pushes) | – | – | – | – | – | – | – | – | – | 0.0047 | – | 0.1444 |",
]
ORDER = ["| case | DOF | comparison | paper | ours | verdict |", "|---|---|---|---|---|---|"]
TABLE2_ORDER = ["", "Does the paper's ordering of RMSE hold here? ('<': lower is better)", "", *ORDER,
                "| s1_nominal | z | RPD vs PD | RPD < PD | RPD < PD | holds |",
                "| s1_nominal | z | RPD vs PID | RPD < PID | RPD > PID | **fails** |"]
TABLE3 = [
    "", "### Table 3: INT, integral of |tau|", "",
    "(depth in N s, yaw in N m s; ours integrate the applied body-frame Z and N)", "",
    "| case | PD z ours | PD z paper | PD psi ours | PD psi paper | PID z ours | PID z paper | PID psi ours | "
    "PID psi paper | RPD z ours | RPD z paper | RPD psi ours | RPD psi paper |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    "| 1 (s1_nominal) | 3221 | 3221 | 415 | 414 | – | 2977 | – | 388 | 3000 | 3570 | 300 | 323 |",
    "| 2 (s2_parametric) | – | 7634 | – | 731 | – | 7605 | – | 540 | – | 6545 | – | 479 |",
    "| 3 (s3_payload) | – | 1902 | – | 509 | – | 2103 | – | 567 | – | 2338 | – | 573 |",
    "| 4 (s4_pushes) | – | – | – | – | – | – | – | – | – | 3711 | – | 558 |",
    "", "Does the paper's ordering of INT hold here? ('<': lower is better)", "", *ORDER,
    "| s1_nominal | z | RPD vs PD | RPD > PD | RPD < PD | **fails** |",
    "| s1_nominal | psi | RPD vs PD | RPD < PD | RPD < PD | holds |",
]
TABLE3B = [
    "", "### Table 3b (this simulation only): chatter, the RMS of the applied force's change per sample", "",
    "(depth in N, yaw in N m; the paper reports no such measure)", "",
    "| case | PD z | PD psi | PID z | PID psi | RPD z | RPD psi | BS z | BS psi | RBS z | RBS psi |",
    "|---|---|---|---|---|---|---|---|---|---|---|",
    "| 1 (s1_nominal) | 1.235 | 0.500 | – | – | – | – | – | – | – | – |",
    "| 2 (s2_parametric) | – | – | – | – | – | – | – | – | – | – |",
    "| 3 (s3_payload) | – | – | – | – | – | – | – | – | – | – |",
    "| 4 (s4_pushes) | – | – | – | – | – | – | – | – | – | – |",
]
TABLE4 = [
    "", "### Table 4: RMSE, BS and RBS", "", "(z in m, psi in deg)", "",
    "| case | BS z ours | BS z paper | BS psi ours | BS psi paper | RBS z ours | RBS z paper | RBS psi ours | "
    "RBS psi paper |",
    "|---|---|---|---|---|---|---|---|---|",
    "| 1 (s1_nominal) | 0.0136 | 0.0136 | 1.0266 | 0.3422 | 0.0136 | 0.0034 | 1.6458 | 0.5486 |",
    "| 2 (s2_parametric) | – | 0.0565 | – | 1.1641 | – | 0.0018 | – | 0.4423 |",
    "", "Does the paper's ordering of RMSE hold here? ('<': lower is better)", "", *ORDER,
    "| s1_nominal | z | RBS vs BS | RBS < BS | RBS > BS | **fails** |",  # a tie is not 'lower'
    "| s1_nominal | psi | RBS vs BS | RBS > BS | RBS > BS | holds |",
]
TABLE5 = [
    "", "### Table 5 (this simulation only): the STA observer against the true lumped disturbance", "",
    "(RPD; error of d_hat in m/s2 for z, rad/s2 for psi, after the first convergence; convergence: the 0.5 s mean "
    "error within 0.05 for 1 s, from the start and, in brackets, the longest after a push or a payload event; "
    "outside: share of samples the estimate moved at its maximum rate h K2/2)", "",
    "| case | sensor noise | converge s z | RMS z | max z | outside z | converge s psi | RMS psi | max psi | "
    "outside psi |",
    "|---|---|---|---|---|---|---|---|---|---|",
    "| 1 (s1_nominal) | yes | 1.23 (3.46) | 0.012 | 0.100 | 13 % | 2.00 | 0.500 | 2.250 | – |",
    "| 1 (s1_nominal) | no | 0.50 | 0.001 | 0.002 | 0 % | – | – | – | 100 % |",
    "| 3 (s3_payload) | no | 0.50 | 0.001 | 0.002 | 0 % | – | – | – | 100 % |",
]


def test_agreement_counts_both_ends_of_the_factor_of_3_and_names_the_entries_outside():
    """1/3 and 3 exactly are within; 0.3, 3.5 and 4 are not; a missing entry is in neither list, and the
    entries after it are still read. A bound taken strictly (<), widened (1/4, 4) or narrowed (2/3), or the
    ratio inverted, moves an entry across."""
    inside, outside = agreement(SUMMARY)
    assert inside == ["s1_nominal PD z (3x)", "s1_nominal PID psi (0.33x)", "s1_nominal RPD z (1x)",
                      "s1_nominal BS z (1x)", "s1_nominal BS psi (3x)", "s1_nominal RBS psi (3x)",
                      "s2_parametric PD psi (1x)"]
    assert outside == ["s1_nominal PD psi (3.5x)", "s1_nominal PID z (0.3x)", "s1_nominal RBS z (4x)"]


def test_a_table_puts_ours_beside_the_papers_per_law_and_dof_and_a_dash_where_either_is_missing():
    """Table 2's 13 columns in law, DOF, ours-then-paper order, a row per scenario numbered from 1, four
    digits; PD and PID have no paper value in scenario 4. Columns swapped, the scenarios numbered from 0, a
    DOF's value read from the other DOF's, or a dash for a value all change a line."""
    from cosim.paper import PAPER_RMSE

    assert _table("Table 2: RMSE, PD, PID and RPD", "rmse", PAPER_RMSE, SUMMARY, ("PD", "PID", "RPD"), SCENARIOS,
                  4, "z in m, psi in deg") == TABLE2


def test_a_measure_the_paper_lacks_has_our_columns_alone():
    assert _table("T", "chatter", {}, SUMMARY, ("PD", "RBS"), ["s1_nominal"], 2, "u") == [
        "### T", "", "(u)", "", "| case | PD z | PD psi | RBS z | RBS psi |", "|---|---|---|---|---|",
        "| 1 (s1_nominal) | 1.23 | 0.50 | – | – |"]


def test_an_ordering_holds_when_ours_falls_the_same_side_as_the_papers_and_a_tie_is_not_lower():
    """RPD vs PID in depth: the paper 0.0027 < 0.0083, ours 0.0027 > 0.00249: fails. RBS vs BS in depth: ours
    tie at 0.0136, which is not RBS < BS, so it fails against the paper's 0.0034 < 0.0136 ('<=' would
    make it hold). Pairs with a value missing (RPD's yaw) give no line."""
    from cosim.paper import PAPER_RMSE

    assert _orderings("rmse", PAPER_RMSE, SUMMARY, [("RPD", "PD"), ("RPD", "PID")], SCENARIOS) == TABLE2_ORDER
    assert _orderings("rmse", PAPER_RMSE, SUMMARY, [("RBS", "BS")], SCENARIOS[:2]) == TABLE4[-7:]


def test_an_ordering_is_strict_on_both_sides_when_the_values_tie():
    """A paper of ties: A = B in the paper and in ours is 'A > B' on both sides (not lower), and holds;
    A below B in ours only fails. '<=' for '<' on either side turns a tie into 'A < B'. A scenario the paper
    lacks gives no line, and a DOF missing from ours (t's depth) leaves the next DOF's line."""
    paper = {"s": {"A": (1.0, 2.0), "B": (1.0, 3.0)}, "t": {"A": (1.0, 1.0), "B": (2.0, 2.0)}}
    ours = {sc: {"A": {"m": {"z": 5.0, "psi": 1.0}}, "B": {"m": {"z": 5.0, "psi": 1.0}}} for sc in ("s", "u")}
    ours["t"] = {"A": {"m": {"psi": 1.0}}, "B": {"m": {"z": 1.0, "psi": 2.0}}}
    assert _orderings("m", paper, ours, [("A", "B")], ["s", "u", "t"])[5:] == [
        "| s | z | A vs B | A > B | A > B | holds |", "| s | psi | A vs B | A < B | A > B | **fails** |",
        "| t | psi | A vs B | A < B | A < B | holds |"]


def test_table_5_shows_the_noisy_and_quiet_runs_with_the_longest_convergence_after_an_event_in_brackets():
    """The bracket appears only with more than one event (z: 2 events, so 1.23 (3.46); psi: 1, so 2.00
    alone); RMS and max to three digits; outside as a percentage (0.126 -> 13 %), a dash when not computed.
    The noise-free rerun is the second row; a scenario with no observer entry (2, 4) has none, and one with
    the noise-free rerun alone (3) has that row."""
    assert _observer_table(SUMMARY, SCENARIOS) == TABLE5[1:]


def test_tables_md_is_the_agreement_then_tables_2_3_3b_4_5_then_the_sweep_and_the_realistic_setting():
    """The whole file, in order. The realistic setting's summary is scenario 2's RPD alone, 3x and 1x the
    paper's: 2 of 2 within, none outside, and its tables labelled."""
    realistic = {"s2_parametric": {"RPD": {"rmse": {"z": 0.0519, "psi": 0.0479}}}}
    text = tables_markdown(SUMMARY, realistic, "The sweep, in a sentence.")
    head = ["# Tables 2-5: this simulation beside the paper's experiments", ""]
    body = head + AGREEMENT + TABLE2 + TABLE2_ORDER + TABLE3 + TABLE3B + TABLE4 + TABLE5
    assert text.startswith("\n".join(body) + "\n")
    rest = text[len("\n".join(body)) + 1:].split("\n")
    setting = "sensor chain and thrusters"
    assert rest[:6] == ["", "The sweep, in a sentence.", "",
                        "## Leonard's sensor chain and thrusters (plant sensors = 1, thrusters = 1)", "",
                        f"{setting}: 2 of 2 RMSE entries of Tables 2 and 4 are within a factor of 3 of the "
                        "paper's; outside: none."]
    assert rest[7] == f"### Table 2 ({setting}): RMSE, PD, PID and RPD"
    assert "| 2 (s2_parametric) | – | 0.0613 | – | 2.1718 | – | 0.0319 | – | 0.2747 | 0.0519 | 0.0173 | 0.0479 " \
           "| 0.0479 |" in rest
    assert f"### Table 4 ({setting}): RMSE, BS and RBS" in rest
    assert rest[-2:] == ["", ""] and text.endswith("\n\n")  # the realistic block ends with a blank line
    assert tables_markdown(SUMMARY) == "\n".join(body) + "\n"  # neither sweep nor realistic setting
