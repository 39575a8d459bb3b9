"""``auv-cosim``: build, run, paper, validate, plot, export. Exit 0 on success, 1 when a run or a
validation failed (results up to the failure are on disk), 2 when the input was wrong."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from fmus.build import DEFAULT_OUT, RECIPES, VERSIONS

from .clock import OVERRUN_POLICIES, check_rtf
from .errors import CosimError, CosimWarning
from .master import ALGORITHMS, DEFAULT_ALGORITHM
from .studies.campaign import CampaignError
from .studies.inference import INFERENCE_FILE
from .studies.store import IdentityError


def _laws(text: str | None):
    return [law.strip() for law in text.split(",") if law.strip()] if text else None


def cmd_build(args) -> int:
    from fmus.build import build

    for path in build(args.out):
        print(path)
    return 0


SYSTEM_FILES = (".ssd", ".ssp")


def _rtf(text: str) -> float:
    try:
        return check_rtf(float(text))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None


def _live_options(r) -> None:
    """``run``'s options for real-time scheduling and the live stream (cosim/scheduling.py, cosim/stream.py)."""
    from .scheduling import DEFAULT_PRIORITY

    r.add_argument("--no-rt-scheduling", action="store_true", help="with --realtime, do not ask for SCHED_FIFO, "
                   "locked memory or a CPU (asked by default; what the run got is in realtime.scheduling)")
    r.add_argument("--rt-priority", type=int, default=None, help=f"with --realtime, the SCHED_FIFO priority, 1-99 "
                   f"(default {DEFAULT_PRIORITY})")
    r.add_argument("--cpu", type=int, default=None, help="with --realtime, pin the loop to this CPU")
    r.add_argument("--stream", default=None, metavar="udp://HOST:PORT", help="send each step as one JSON object to "
                   "this address, as PlotJuggler's UDP server reads it (docs/live-stream.md)")
    r.add_argument("--signals", default=None, help="with --stream, comma-separated outputs or patterns, e.g. "
                   "plant.eta.z,controller.d_hat.* (default: eta, eta_d, tau and d_hat of every component)")


def _live_arguments(args) -> dict:
    """The keywords of cosim.api.run for --realtime and the live options, checked against each other."""
    if not args.realtime and (args.rtf is not None or args.overrun is not None):
        raise ValueError("--rtf and --overrun pace a run in real time: give --realtime too")
    scheduling = {"--no-rt-scheduling": args.no_rt_scheduling, "--rt-priority": args.rt_priority is not None,
                  "--cpu": args.cpu is not None}
    given = [name for name, on in scheduling.items() if on]
    if given and not args.realtime:
        raise ValueError(f"{', '.join(given)}: real-time scheduling is for a paced run: give --realtime too")
    if args.no_rt_scheduling and len(given) > 1:
        raise ValueError(f"--no-rt-scheduling with {', '.join(given[1:])}: choose one")
    if args.signals and not args.stream:
        raise ValueError("--signals chooses what --stream sends: give --stream too")
    live = dict(realtime=args.realtime, rtf=args.rtf or 1.0, overrun=args.overrun or OVERRUN_POLICIES[0],
                rt_scheduling=not args.no_rt_scheduling, cpu=args.cpu, stream=args.stream, signals=_laws(args.signals))
    return live if args.rt_priority is None else {**live, "rt_priority": args.rt_priority}


def _live_report(law: str, entry: dict) -> None:
    """What the loop ran under and what the stream sent, one line each."""
    sched = entry.get("realtime", {}).get("scheduling")
    if sched:
        print(f"{law}: scheduling {sched['policy']} priority {sched['priority']}, CPU {sched['cpus']}, memory "
              f"{'locked' if sched['memory_locked'] else 'not locked'}"
              + (f"; refused: {', '.join(p['what'] for p in sched['refused'])}" if sched["refused"] else ""))
    if "stream" in entry:
        st = entry["stream"]
        print(f"{law}: streamed {st['sent']} messages to {st['url']} ({len(st['signals'])} signals), "
              f"{st['failed']} failed sends" + (f" ({', '.join(st['errors'])})" if st["errors"] else ""))


def cmd_run(args) -> int:
    from .api import run, run_file

    pacing = _live_arguments(args)
    target = args.system or args.scenario
    if args.stop is not None:
        _check_stop(args.stop, target)
    try:
        if Path(target).suffix in SYSTEM_FILES:
            if args.law:
                raise CosimError(f"--law {args.law}: a system file runs the law its controller is bound to")
            entries = run_file(target, out=args.out, algorithm=args.algorithm, stop_time=args.stop,
                               progress=not args.quiet, **pacing)
        else:
            entries = run(target, laws=_laws(args.law), out=args.out, algorithm=args.algorithm or DEFAULT_ALGORITHM,
                          fmu_dir=args.fmus, stop_time=args.stop, progress=not args.quiet, fmi=args.fmi, **pacing)
    except CosimError as err:
        if err.result is None:
            raise
        entries = err.result
    failed = False
    for law, e in entries.items():
        if not e["complete"]:
            failed = True
            print(f"{law}: INCOMPLETE at t = {e['stop_time']:.2f} s: {e['error']}", file=sys.stderr)
        rm = ", ".join(f"{d} {v:.4f}" for d, v in e.get("rmse", {}).items())
        print(f"{law}: RMSE {rm}  (m, deg)")
        if "realtime" in e:
            rt = e["realtime"]
            late = rt["lateness_s"]
            print(f"{law}: real time x{rt['rtf']:g}: lateness p99 {late['p99'] * 1e3:.3f} ms, max "
                  f"{late['max'] * 1e3:.3f} ms; {rt['overruns']} overruns; drift {rt['drift_s'] * 1e3:.3f} ms")
        _live_report(law, e)
    print(f"results in {Path(args.out).resolve()}")
    return 1 if failed else 0


def _check_stop(stop: float, target: str) -> None:
    """--stop against the step of what it stops, refused naming --stop (not the scenario file it came with)."""
    from .scenario import ScenarioError, check_horizon, load_scenario
    from .ssp import read_ssd

    step = (read_ssd(target) if Path(target).suffix in SYSTEM_FILES else load_scenario(target)).step_size
    try:
        check_horizon(stop, step, stop_name="--stop")
    except ScenarioError as err:
        raise ScenarioError(f"{err} (the step is {target}'s)" if "divide" in str(err) else str(err)) from None


def cmd_paper(args) -> int:
    if args.tank:
        return _tank(args)
    for option in ("samples", "workers", "scheduler", "serial", "fixed_gains", "envelope"):
        if getattr(args, option):
            print(f"auv-cosim: error: --{option.replace('_', '-')} goes with --tank", file=sys.stderr)
            return 2
    from .paper import reproduce

    tables = reproduce(args.out, algorithm=args.algorithm or DEFAULT_ALGORITHM, fmu_dir=args.fmus,
                       progress=not args.quiet, fmi=args.fmi)
    print(tables.read_text())
    print(f"figures in {tables.parent / 'figures'}; tables in {tables}")
    return 0


def _tank(args) -> int:
    from .studies.inference import load_inference, run_inference, tank_of
    from .studies.tank import load_tank, run_tank

    out = Path(args.out) / "tank"
    pool = dict(fmu_dir=args.fmus, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                progress=not args.quiet, fmi=args.fmi)
    named = tank_of(args.tank)
    if args.envelope and (named is None or args.fixed_gains):
        print("auv-cosim: error: --envelope goes with the inference (an inference file), not a fixed-gain "
              "distribution", file=sys.stderr)
        return 2
    if named is None or args.fixed_gains:  # the pool's conditions alone, with today's gains: the prior view
        tank = load_tank(named or args.tank, samples=args.samples)
        if args.algorithm:
            tank.algorithm = args.algorithm
        result = run_tank(tank, out, **pool)
        what = "distribution"
    else:
        inference = load_inference(args.tank, samples=args.samples)
        if args.algorithm:
            inference.tank.algorithm = args.algorithm
        if args.envelope:
            from .studies.envelope import run_envelope

            result = run_envelope(inference, out, **pool)
            print(result.with_suffix(".md").read_text())
            print(f"the bound in {result}; report in {result.with_suffix('.md')}; the inference's in "
                  f"{out / 'tank.md'}")
            return 0
        result = run_inference(inference, out, **pool)
        what = "prior, posterior and held-out predictions"
    print((out / "tank.md").read_text())
    print(f"{what} in {result}; report in {out / 'tank.md'}; runs in {out}")
    return 0


def cmd_validate(args) -> int:
    from fmpy.validation import validate_fmu

    from .api import ensure_fmus

    versions = [args.fmi] if args.fmi else list(VERSIONS)
    paths = args.fmu or [ensure_fmus(args.fmus, v) / f"{r.name}.fmu" for v in versions for r in RECIPES]
    bad = 0
    for path in paths:
        if not Path(path).exists():
            raise FileNotFoundError(f"{path}: no such file")
        messages = validate_fmu(str(path))
        bad += bool(messages)
        print(f"{path}: {'valid' if not messages else '; '.join(messages)}")
        tool = _exporter_gap(path, messages)
        if tool:
            print(f"{path}: that is a known gap of {tool}'s exporter, not of your model: it writes no "
                  "InitialUnknowns; the FMU still runs (our master, fmpy, libcosim and ecos take it)")
    return 1 if bad else 0


# messages fmpy's validate_fmu gives every FMU an exporter writes, whatever the model: (tool, message prefix)
EXPORTER_GAPS = (("PythonFMU", "ModelStructure/InitialUnknowns does not contain the expected set of variables"),)


def _exporter_gap(path, messages: list[str]) -> str | None:
    """The exporting tool, if every message is that tool's known gap (EXPORTER_GAPS)."""
    from fmpy import read_model_description

    if not messages:
        return None
    tool = read_model_description(str(path), validate=False).generationTool or ""
    gaps = [prefix for name, prefix in EXPORTER_GAPS if tool.startswith(name)]
    return tool if all(any(m.startswith(g) for g in gaps) for m in messages) else None


def cmd_plot(args) -> int:
    from .plots import plot_results

    if not Path(args.results).is_dir():
        print(f"auv-cosim: error: {args.results} is not a results directory", file=sys.stderr)
        return 2
    for path in plot_results(args.results, args.out):
        print(path)
    return 0


def cmd_campaign(args) -> int:
    from .studies.campaign import load_campaign, run_campaign
    from .studies.report import write_report

    campaign = load_campaign(args.file, samples=args.samples)
    out = Path(args.out or Path("results") / "campaigns" / campaign.name)
    run_campaign(campaign, out, fmu_dir=args.fmus, workers=args.workers, scheduler=args.scheduler,
                 serial=args.serial, progress=not args.quiet, keep_failed=args.keep_failed, restart=args.restart,
                 fmi=args.fmi)
    report = write_report(out)
    print(report.read_text())
    print(f"results in {out / 'results.csv'}; report in {report}")
    return 0


def cmd_tune(args) -> int:
    from .studies.tune import load_tuning, run_tuning

    tuning = load_tuning(args.file, trials=args.trials)
    out = Path(args.out or Path("results") / "tuning" / tuning.name)
    report = run_tuning(tuning, out, fmu_dir=args.fmus, workers=args.workers, scheduler=args.scheduler,
                        serial=args.serial, progress=not args.quiet, fmi=args.fmi)
    print(report.read_text())
    print(f"front in {out / 'pareto.csv'}, figure {out / 'pareto.png'}, scenarios in {out / 'front'}, "
          f"choice {out / 'best.toml'}")
    return 0


def cmd_export(args) -> int:
    import tempfile

    from .api import ensure_fmus
    from .ecos import export_remote, parse_remote
    from .scenario import build_system, load_scenario, write_system
    from .ssp import pack_ssp

    out = Path(args.out)
    if out.suffix not in SYSTEM_FILES:
        raise CosimError(f"--out {args.out}: export writes a .ssd (the system, its FMUs by relative path) or a "
                         f".ssp (an archive with the FMUs inside), not {out.suffix or 'a file without a suffix'}")
    if "," in args.law:
        raise CosimError(f"--law {args.law}: export takes exactly one law (a system runs one); export once per law")
    system = build_system(load_scenario(args.scenario), args.law, ensure_fmus(args.fmus, args.fmi),
                          algorithm=args.algorithm)
    remote = parse_remote(args.remote, [c.name for c in system.components]) if args.remote else None
    if out.suffix == ".ssp":
        with tempfile.TemporaryDirectory() as tmp:  # the archive only: no SSD is left beside it
            print(pack_ssp(write_system(system, Path(tmp) / "SystemStructure.ssd"), out))
    else:
        print(write_system(system, out))
    if remote:
        print(f"run it in ecos: {export_remote(out, system, remote)}")
    return 0


def cmd_scenarios(args) -> int:
    from .scenario import SCENARIO_DIR, load_scenario

    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        scenario = load_scenario(path)
        print(f"{scenario.name:20} {scenario.title}  (laws {', '.join(scenario.laws)}; {scenario.stop_time:g} s)")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-cosim", description="FMI co-simulation of the STA-observer robust PD "
                                "for underwater vehicles (Guerrero et al.)")
    sub = p.add_subparsers(dest="command", required=True)

    def fmus(sp, fmi_default="2"):
        sp.add_argument("--fmus", default=None, help=f"build folder of the FMUs (default {DEFAULT_OUT}, built if "
                        "missing); FMI 3.0 ones are in its fmi3/; a folder named here must exist (auv-cosim build "
                        "--out DIR makes one)")
        sp.add_argument("--fmi", default=fmi_default, help="FMI version of the FMUs: 2 or 3, or per component for a "
                        f"mixed system, e.g. controller=3 (default {fmi_default or 'both'})")

    def common(sp, out_default, default_algorithm: str):
        sp.add_argument("--out", default=out_default, help=f"output folder (default {out_default})")
        fmus(sp)
        sp.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                        help=f"coupling scheme (default {default_algorithm}); gauss-seidel steps the controller "
                        "first, so it reads, computes and sends within one sample as on the paper's vehicle; jacobi "
                        "is what libcosim and ecos run; the controller is told the command delay each imposes")
        sp.add_argument("--quiet", action="store_true", help="no progress lines")

    b = sub.add_parser("build", help="build every FMU, FMI 2.0 and FMI 3.0 (into OUT/fmi3)")
    b.add_argument("--out", default=str(DEFAULT_OUT), help=f"build folder (default {DEFAULT_OUT})")
    b.set_defaults(func=cmd_build)
    r = sub.add_parser("run", help="run one scenario for one or more laws, or a system file as it is")
    r.add_argument("system", nargs="?", default=None, help="a system file to run as it is: FILE.ssd, or FILE.ssp "
                   "with its FMUs inside (instead of --scenario)")
    r.add_argument("--scenario", default="s1_nominal", help="scenario name (cosim/scenarios), TOML file, or a "
                   ".ssd/.ssp system file")
    r.add_argument("--law", default=None, help="comma-separated laws, e.g. PD,RPD (default: the scenario's)")
    r.add_argument("--stop", type=float, default=None, help="stop time in s (default: the scenario's)")
    r.add_argument("--realtime", action="store_true", help="pace each step to a monotonic wall clock; the timing "
                   "goes to summary.json's 'realtime' and OUT/<scenario>/realtime/")
    r.add_argument("--rtf", type=_rtf, default=None, help="real-time factor with --realtime (default 1: real time)")
    r.add_argument("--overrun", choices=OVERRUN_POLICIES, default=None, help="with --realtime, after a step that "
                   f"ran past the next deadline: {OVERRUN_POLICIES[0]} (default) runs the due steps at once, skip "
                   "gives up the missed deadlines")
    _live_options(r)
    common(r, "results", f"{DEFAULT_ALGORITHM}, the paper's loop, as for paper; a system file: the one it records")
    r.set_defaults(func=cmd_run)
    pp = sub.add_parser("paper", help="the whole reproduction: scenarios 1-4, every law, figures, Tables 2-5; "
                        "with --tank, the tables over a distribution of pool conditions")
    common(pp, "results/paper", f"{DEFAULT_ALGORITHM}, the paper's loop, as for run; with --tank, the tank file's")
    pp.add_argument("--tank", nargs="?", const=str(INFERENCE_FILE), default=None, metavar="FILE",
                    help="instead, the pool's unknowns inferred from the tank's baselines and the observer's cells "
                    "predicted out of sample (default file: "
                    f"{INFERENCE_FILE.relative_to(INFERENCE_FILE.parents[3])}; a tank file runs its fixed-gain "
                    "distribution) into OUT/tank; resumable")
    pp.add_argument("--fixed-gains", action="store_true", help="with --tank: the pool's distribution with "
                    "today's fixed gains (the prior view of before the inference)")
    pp.add_argument("--envelope", action="store_true", help="with --tank: after the inference, the observer's "
                    "cells over its whole gain box on posterior draws: how many any tuning could cover (an oracle, "
                    "into OUT/tank/envelope)")
    pp.add_argument("--samples", type=int, default=None, help="with --tank: prior draws (with --fixed-gains: "
                    "draws of the pool's conditions; default: the file's)")
    pp.add_argument("--workers", type=int, default=None, help="with --tank: local Dask workers (default: one per "
                    "core)")
    pp.add_argument("--scheduler", default=None, help="with --tank: address of an existing Dask scheduler")
    pp.add_argument("--serial", action="store_true", help="with --tank: run in this process (debugging)")
    pp.set_defaults(func=cmd_paper)
    v = sub.add_parser("validate", help="fmpy's validate_fmu on FMUs (default: the built ones)")
    v.add_argument("fmu", nargs="*", help="FMU files to validate (default: every built FMU of --fmi)")
    fmus(v, None)
    v.set_defaults(func=cmd_validate)
    pl = sub.add_parser("plot", help="draw the figures of a results directory")
    pl.add_argument("results", help="a results folder written by run or paper (holds summary.json)")
    pl.add_argument("--out", default=None, help="figure folder (default RESULTS/figures)")
    pl.set_defaults(func=cmd_plot)
    c = sub.add_parser("campaign", help="a Monte-Carlo campaign on Dask; rerunning the same command resumes")
    c.add_argument("file", help="campaign TOML file (see examples/campaign.toml)")
    c.add_argument("--samples", type=int, default=None, help="override the file's sample count")
    c.add_argument("--workers", type=int, default=None, help="local Dask workers (default: one per core)")
    c.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (tcp://host:8786)")
    c.add_argument("--serial", action="store_true", help="run in this process, one after the other (debugging)")
    c.add_argument("--out", default=None, help="output folder (default results/campaigns/<name>)")
    fmus(c)
    c.add_argument("--keep-failed", action="store_true", help="keep failed runs instead of retrying them")
    c.add_argument("--restart", action="store_true", help="discard the results in --out of a different campaign")
    c.add_argument("--quiet", action="store_true", help="no progress lines")
    c.set_defaults(func=cmd_campaign)
    t = sub.add_parser("tune", help="robust gain search over a campaign's uncertainty (resumable)")
    t.add_argument("file", help="tuning TOML file (see examples/tune.toml)")
    t.add_argument("--trials", type=int, default=None, help="override the file's trial budget")
    t.add_argument("--workers", type=int, default=None, help="local Dask workers (default: one per core)")
    t.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    t.add_argument("--serial", action="store_true", help="run in this process (debugging)")
    t.add_argument("--out", default=None, help="output folder (default results/tuning/<name>)")
    fmus(t)
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.set_defaults(func=cmd_tune)
    e = sub.add_parser("export", help="write a scenario's system for other tools (.ssd, or .ssp with the FMUs)")
    e.add_argument("--scenario", default="s1_nominal", help="scenario name (auv-cosim scenarios) or TOML file "
                   "(default s1_nominal)")
    e.add_argument("--law", default="RPD", help="the one law the system runs: PD, PID, RPD, BS or RBS (default RPD)")
    e.add_argument("--out", default="system.ssp", help="system.ssd (the FMUs by relative path) or system.ssp (an "
                   "archive with the FMUs inside; nothing else is written) (default system.ssp)")
    e.add_argument("--algorithm", choices=ALGORITHMS, default="jacobi",
                   help="the coupling the system is written for: it is recorded in the SSD and sets the controller's "
                   "delay (default jacobi, what libcosim and ecos run)")
    e.add_argument("--remote", default=None, help="components ecos runs through proxyfmu: plant=local (a process of "
                   "its own here) or plant=HOST:PORT ('proxyfmu boot --port PORT' on HOST), comma-separated; a "
                   "CsvConfig for ecos is written beside the system")
    fmus(e)
    e.set_defaults(func=cmd_export)
    s = sub.add_parser("scenarios", help="list the scenarios that --scenario NAME takes")
    s.set_defaults(func=cmd_scenarios)
    return p


def _warn_once(show):
    """A warnings.showwarning that prints each CosimWarning's text once per command (an FMU's warning
    comes back from every run and every campaign sample) and passes other warnings to ``show``."""
    shown = set()

    def warn(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, CosimWarning):
            return show(message, category, filename, lineno, file, line)
        if str(message) not in shown:
            shown.add(str(message))
            print(f"auv-cosim: warning: {message}", file=sys.stderr)

    return warn


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", CosimWarning)
        warnings.showwarning = _warn_once(warnings.showwarning)
        return _run(args)


def _run(args) -> int:
    try:
        return args.func(args)
    except (CampaignError, IdentityError, FileNotFoundError, ValueError) as err:  # ScenarioError, SspError
        print(f"auv-cosim: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # an output that could not be written: what exists is marked incomplete
        where = f"{err.filename}: " if err.filename and str(err.filename) not in str(err) else ""
        print(f"auv-cosim: error: {where}{err.strerror if where and err.strerror else err}", file=sys.stderr)
        return 1
    except CosimError as err:  # a run that failed midway (its log is written), or an FMU that refused its setup
        print(f"auv-cosim: error: {err}", file=sys.stderr)
        return 1 if err.result is not None else 2
    except KeyboardInterrupt:
        print("auv-cosim: interrupted; summary.json holds every run that finished, and the interrupted one up to "
              "its last step", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
