"""Command-line entry points of the sim-to-real diagnosis: synth, diagnose, blind.

``add_diagnosis_parsers(subparsers)`` adds the three subcommands to the
project's parser (``master/cli.py``); each sets ``execute`` to
:func:`synth_main`, :func:`diagnose_main` or :func:`blind_main`, which take
the parsed :class:`argparse.Namespace` and return the exit code.
"""
from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from ..errors import VbiError

log = logging.getLogger(__name__)


def _quiet_dask() -> None:
    for name in ("distributed", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.WARNING)


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    if text.startswith("[") and text.endswith("]"):
        return [_value(t.strip()) for t in text[1:-1].split(",") if t.strip()]
    return text


def parse_params(items) -> dict:
    """``["height_m=0.004", "wheelset=3"]`` → {"height_m": 0.004, "wheelset": 3}."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise VbiError(f"--param {item!r} must be NAME=VALUE")
        key, val = item.split("=", 1)
        out[key.strip()] = _value(val.strip())
    return out


def _speeds(text: str) -> list[float]:
    try:
        speeds = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise VbiError(f"--speeds {text!r} must be comma-separated numbers [km/h]") from None
    if not speeds or any(not math.isfinite(s) or s <= 0 for s in speeds):
        raise VbiError(f"--speeds {text!r} must hold positive speeds [km/h]")
    return speeds


def parse_effects(groups, params) -> list[tuple[str, dict]]:
    """``--effect ID [NAME=VALUE ...]`` groups (repeatable) → [(id, {name: value})].

    The old form ``--effect ID --param NAME=VALUE ...`` gives its parameters to the one
    effect; ``--effect none`` (alone) means no effect."""
    effects = []
    for group in groups or []:
        effect_id, rest = group[0], group[1:]
        if effect_id == "none":
            if rest or len(groups) > 1:
                raise VbiError("--effect none stands alone and takes no parameters")
            continue
        effects.append((effect_id, parse_params(rest)))
    if params:
        if len(effects) != 1:
            raise VbiError("--param needs exactly one --effect (give several effects their "
                           "parameters as --effect ID NAME=VALUE ...)")
        effects[0][1].update(parse_params(params))
    return effects


def _temperatures(text: str | None):
    """``LOW:HIGH`` (drawn per passage) or comma-separated values [°C] (one, or one per passage)."""
    from .synth import TemperatureRange
    if text is None:
        return None
    try:
        if ":" in text:
            low, high = text.split(":", 1)
            return TemperatureRange(float(low), float(high))
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise VbiError(f"--temperatures-c {text!r} must be LOW:HIGH or comma-separated "
                       "numbers [°C]") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise VbiError(f"--temperatures-c {text!r} must hold finite temperatures [°C]")
    return values


def synth_main(args) -> int:
    from .effects import CATALOGUE, FIELD_ONLY
    from .synth import FieldSettings, answer_path_for, synthesize
    settings = FieldSettings(sample_rate_hz=args.sample_rate, displacement_noise_m=args.noise_disp,
                             acceleration_noise_m_s2=args.noise_acc, substeps=args.substeps)
    effects = parse_effects(args.effect, args.param)
    for effect_id, _ in effects:
        if effect_id not in CATALOGUE and effect_id not in FIELD_ONLY:
            raise VbiError(f"--effect {effect_id!r} is unknown (known: none, "
                           f"{', '.join(sorted(CATALOGUE) + sorted(FIELD_ONLY))})")
    if args.sensors and args.sensor_x is not None:
        raise VbiError("give either --sensors or --sensor-x, not both")
    compositions = [c.strip() for c in args.compositions.split(",") if c.strip()] \
        if args.compositions else None
    if args.draw_compositions and not compositions:
        raise VbiError("--draw-compositions needs --compositions")
    out = Path(args.output)
    if (out / "campaign.json").exists() and not args.force:
        raise VbiError(f"{out} already holds a campaign (use --force to overwrite)")
    answer_path = Path(args.answer) if args.answer else answer_path_for(out)
    if answer_path.resolve().is_relative_to(out.resolve()):
        raise VbiError(f"the answer file {answer_path} must not lie inside the campaign folder")
    answer = synthesize(out, args.bridge, args.train, _speeds(args.speeds), effects, args.seed,
                        settings, sensor_x_m=args.sensor_x, answer_path=answer_path,
                        sensors=args.sensors, compositions=compositions,
                        draw_compositions=args.draw_compositions,
                        temperatures_c=_temperatures(args.temperatures_c), field=args.field)
    from .campaign import read_campaign
    campaign = read_campaign(out)
    sensors = ", ".join(f"{s.id}@{s.x_m:g} m" for s in campaign.sensors)
    print(f"wrote campaign {out} ({len(campaign.passages)} passages of "
          f"{'/'.join(campaign.compositions)}; sensors {sensors}; field {args.field}; "
          f"effects {', '.join(e['effect'] for e in answer['effects']) or 'none'}) "
          f"and answer {answer_path}")
    return 0


def diagnose_main(args) -> int:
    from .diagnose import diagnose
    _quiet_dask()
    out = Path(args.output) if args.output else Path(str(args.campaign).rstrip("/") + ".diagnosis")
    report = diagnose(args.campaign, out, baseline_model=args.baseline_model,
                      scheduler=args.scheduler, workers=args.workers,
                      candidates=args.candidates.split(",") if args.candidates else None,
                      figures=not args.no_figures, check_fmus=not args.no_fmu_check,
                      fmu_dir=args.fmu_dir, timing=not args.no_timing)
    print(report_summary(report))
    print(f"wrote {out / 'report.json'}, {out / 'report.md'} and figures "
          f"({report['runtime']['total_s']:.0f} s)")
    return 0


def _interval(bounds) -> str:
    return f" [{bounds[0]:.4g}, {bounds[1]:.4g}]" if bounds else ""


def report_summary(report: dict) -> str:
    """A few lines for the terminal from a report (version 1 or 2): the verdict, every
    effect found with its parameters, 90 % intervals and share, the held-out gap and
    where it lies."""
    conf = f" (confounded with {', '.join(report['confounded_with'])})" \
        if report.get("confounded_with") else ""
    remaining = report.get("remaining")
    rest = f"; the excess left is {remaining}" if report.get("verdicts") and remaining \
        and remaining != "none" else ""
    lines = [f"verdict: {report['verdict']}{conf}{rest}"]
    for v in report.get("verdicts", []):
        params = ", ".join((f"{k} = {val:.4g}{_interval(v.get('intervals', {}).get(k))}"
                            if isinstance(val, (int, float)) else f"{k} = {val}")
                           + (" (at the end of its range)" if k in v.get("at_bound", ()) else "")
                           for k, val in v.get("parameters", {}).items())
        share = v.get("share")
        lines.append(f"  {v['effect']}: {params}" + (f"; share of the excess {share:.0%}"
                                                    if share is not None else ""))
    loc, gap = report["location"], report["gap"]
    where = "/".join(([loc["sensor"]] if "sensor" in loc else []) + [loc["channel"], loc["window"]])
    floor = report.get("noise_floor", {}).get("holdout")
    lines.append(f"held-out gap {gap['holdout_before']:.4f} -> {gap['holdout_after']:.4f}"
                 + (f"{_interval(gap.get('holdout_after_interval'))}" if gap.get(
                     "holdout_after_interval") else "")
                 + (f" (floor {floor:.4f})" if floor is not None else "")
                 + f"; gap lies in {where}/{loc['band_hz'][0]:g}-{loc['band_hz'][1]:g} Hz")
    step = (report.get("model") or {}).get("time_step_s")
    if step is not None:
        lines.append(f"diagnosing model step {step:g} s")
    return "\n".join(lines)


def blind_main(args) -> int:
    from .blind import blind_fields
    _quiet_dask()
    results, summary, table = blind_fields(getattr(args, "field", "old"), args.cases, args.seed,
                                           Path(args.output), scheduler=args.scheduler,
                                           workers=args.workers, use_subprocess=args.subprocess,
                                           reuse_reports=getattr(args, "reuse_reports", False),
                                           only=_case_names(getattr(args, "only", None)))
    print(table)
    return 0


def _case_names(text: str | None) -> tuple[str, ...] | None:
    """``--only field04,field06`` as a tuple of case names (None: every case)."""
    if text is None:
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise ValueError(f"--only {text!r} names no case (e.g. --only field04,field06)")
    return names


def add_diagnosis_parsers(subparsers) -> None:
    """Add ``synth``, ``diagnose`` and ``blind`` to an argparse subparsers object."""
    from vehicle_fmu import LOAD_MODELS
    from .effects import CATALOGUE, FIELD_ONLY
    from .synth import FIELDS, SENSOR_LAYOUTS
    syn = subparsers.add_parser(
        "synth", help="write a synthetic field campaign (vbi-campaign/2) with hidden effects",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write a synthetic campaign folder in the shared format (vbi-campaign/2) "
                    "and, beside it, the answer file with every hidden effect.",
        epilog="examples:\n"
               "  synth --effect entry_step height_m=0.004 -o camp\n"
               "  synth --sensors quarters --compositions RSSR,RSR --temperatures-c 5:25 \\\n"
               "        --effect entry_step height_m=0.004 --effect payload mass_per_car_kg=3000 "
               "-o camp2\n"
               "  synth --sensors mid:15:disp,acc q1:7.5:acc q3:0.75L:acc --field independent "
               "-o camp3\n"
               "  synth --bridge '{preset = \"KO30\", spans_m = [20.0, 25.0], n_elements = [10, 12]}' "
               "\\\n        --sensors fields --effect bridge_stiffness factor=1.2 -o camp4\n\n"
               "sensor layouts (positions as fractions of the span L; 'fields': one sensor "
               "f1, f2, ... at the middle of every field, both channels):\n" + "\n".join(
                   f"  {name:9s} " + " ".join(
                       f"{sid}:{frac:g}L:{','.join(c[:3] if c[0] == 'a' else c[:4] for c in chans)}"
                       for sid, frac, chans in layout)
                   for name, layout in SENSOR_LAYOUTS.items()))
    syn.add_argument("--bridge", default="KO30",
                     help="span preset: KO30 or Radunia; or a preset with overrides in the "
                          "campaign's bridge keys, e.g. a continuous span, as an inline TOML "
                          "table ('{preset = \"KO30\", spans_m = [20.0, 25.0], "
                          "support_stiffness_N_per_m = [inf, 2e9, inf]}') or a TOML file with a "
                          "[bridge] table (old field only)")
    syn.add_argument("--train", default="RSSR",
                     help="the campaign's train: EN57 car letters, e.g. RSSR, or (project "
                          "extension) an axle-list train run as moving forces, an HSLM-A name "
                          "(HSLM-A1 ... HSLM-A10) or a TOML train file with [train] axles = "
                          "[{x_m, load_N}, ...] (passages run it unless --compositions says "
                          "otherwise)")
    syn.add_argument("--compositions", default=None, metavar="C1,C2,...",
                     help="per-passage trains as --train takes them, cycled over the passages "
                          "(e.g. RSSR,RSR or HSLM-A1,HSLM-A4; EN57 and axle lists do not mix)")
    syn.add_argument("--draw-compositions", action="store_true",
                     help="draw each passage's composition from --compositions (by --seed) "
                          "instead of cycling")
    syn.add_argument("--effect", action="append", nargs="+", default=None,
                     metavar=("ID", "NAME=VALUE"),
                     help="a hidden effect and its parameters, repeatable for several effects at "
                          "once (e.g. --effect entry_step height_m=0.004 --effect payload "
                          "mass_per_car_kg=3000); ids: none, " + ", ".join(sorted(CATALOGUE))
                          + "; outside the catalogue: " + ", ".join(sorted(FIELD_ONLY)))
    syn.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="parameter of the one --effect (old form; repeatable)")
    syn.add_argument("--speeds", default="20,30,40,50,60", help="recorded speeds [km/h]")
    syn.add_argument("--temperatures-c", default=None, metavar="LOW:HIGH|T1,T2,...",
                     help="logged deck temperatures [°C]: LOW:HIGH drawn per passage, or one "
                          "value, or one per passage (temperature_stiffness needs them)")
    syn.add_argument("--seed", type=int, default=1, help="noise, offsets and nuisance draws")
    syn.add_argument("--sensors", nargs="+", default=None, metavar="LAYOUT|ID:X[:CH]",
                     help="sensor layout: a name (" + ", ".join(SENSOR_LAYOUTS) + ", fields) or sensors "
                          "ID:X[:CHANNELS], X in m or as a fraction of the span (0.25L), "
                          "CHANNELS disp,acc (default both); default one sensor 'mid' at mid-span (a "
                          "continuous span: the middle of its longest field)")
    syn.add_argument("--sensor-x", type=float, default=None,
                     help="one sensor 'sensor' at this position [m] (old form of --sensors)")
    syn.add_argument("--field", default="old", choices=FIELDS,
                     help="synthetic field: old (master.diagnosis.truth, the diagnosis's span "
                          "model at finer steps with Hertz contact) or independent "
                          "(master.diagnosis.field, written independently of the model)")
    syn.add_argument("--sample-rate", type=float, default=500.0, help="recording rate [Hz]")
    syn.add_argument("--noise-disp", type=float, default=2e-5, help="displacement noise std [m]")
    syn.add_argument("--noise-acc", type=float, default=0.01, help="acceleration noise std [m/s²]")
    syn.add_argument("--substeps", type=int, default=4,
                     help="old field: model steps per preset step")
    syn.add_argument("--answer", default=None,
                     help="answer file (default CAMPAIGN_DIR.answer.json beside the folder)")
    syn.add_argument("--force", action="store_true", help="overwrite an existing campaign")
    syn.add_argument("-o", "--output", required=True, help="campaign folder to write")
    syn.set_defaults(execute=synth_main)

    dia = subparsers.add_parser("diagnose", help="find the unmodelled effect behind a campaign's gap")
    dia.add_argument("campaign", type=Path, help="campaign folder (campaign.json + passage CSVs)")
    dia.add_argument("--baseline-model", default="tmo", choices=tuple(LOAD_MODELS),
                     help="the load model the diagnosis starts from")
    dia.add_argument("-o", "--output", type=Path, default=None,
                     help="output folder (default CAMPAIGN_DIR.diagnosis)")
    dia.add_argument("--scheduler", default=None,
                     help="dask scheduler address (default: a LocalCluster); 'serial' runs in-process")
    dia.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    dia.add_argument("--candidates", default=None, help="comma-separated effect ids (default: all)")
    dia.add_argument("--no-figures", action="store_true", help="skip the figures")
    dia.add_argument("--no-fmu-check", "--no-cosim", dest="no_fmu_check", action="store_true",
                     help="skip the consistency check of the FMUs against the monolithic "
                          "reference on the verdict's held-out passages")
    dia.add_argument("--fmu-dir", default=None,
                     help="folder of the built FMUs for the consistency check (default: fmus/)")
    dia.add_argument("--no-timing", action="store_true",
                     help="take the records' timing as exact: no calibration of channel delays "
                          "and passage speeds (METHOD.md §1), e.g. for a synchronised, "
                          "delay-compensated acquisition")
    dia.set_defaults(execute=diagnose_main)

    bl = subparsers.add_parser("blind", help="blind test of the diagnosis on hidden truths")
    bl.add_argument("--cases", type=int, default=30, help="number of cases")
    bl.add_argument("--seed", type=int, default=1, help="draws of the cases")
    bl.add_argument("-o", "--output", default="results/blind", help="work folder")
    bl.add_argument("--scheduler", default=None, help="dask scheduler address (default: LocalCluster)")
    bl.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    bl.add_argument("--subprocess", action="store_true",
                    help="run each diagnosis as a 'python -m master diagnose' subprocess")
    bl.add_argument("--field", default="old", choices=("old", "independent", "both"),
                    help="the synthetic field: old (master.diagnosis.truth), independent "
                         "(master.diagnosis.field) or both, reported apart")
    bl.add_argument("--reuse-reports", action="store_true",
                    help="independent field: score a case's existing report.json (written after "
                         "its campaign) instead of diagnosing it again")
    bl.add_argument("--only", default=None, metavar="NAMES",
                    help="independent field: score only these cases of the --cases/--seed draw "
                         "(comma-separated names, e.g. field04,field06); the table says so")
    bl.set_defaults(execute=blind_main)
