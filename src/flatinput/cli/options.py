"""The command line's option texts read into the API's options: lists of expressions
and numbers, scenario axes, the loop's options, noise, poles."""

from __future__ import annotations

import argparse
from typing import overload

from ..errors import InputError, OptionError
from ..model.expressions import parse_number

__all__ = ["entries", "numbers", "transition", "axis", "loop_options", "sensing_options", "noise_option",
           "assignments", "poles_option", "sweep_axes", "mismatch_axes"]


def entries(text: str, field: str) -> list[str]:
    """Split a comma-separated option into its entries (commas inside calls kept)."""
    found, depth, current = [], 0, ""
    for char in text:
        depth += char == "("
        depth -= char == ")"
        if char == "," and depth == 0:
            found.append(current)
            current = ""
        else:
            current += char
    found.append(current)
    if any(not e.strip() for e in found):
        raise OptionError("empty entry in a comma-separated list", "--" + field, expression=text)
    return [e.strip() for e in found]


@overload
def numbers(text: str, field: str, names: dict | None = None) -> list[float]: ...
@overload
def numbers(text: None, field: str, names: dict | None = None) -> None: ...
def numbers(text: str | None, field: str, names: dict | None = None) -> list[float] | None:
    """The comma-separated numbers of the option ``--field`` (None where it is not given);
    ``names`` are the constants an entry may use."""
    if text is None:
        return None
    values = []
    for entry in entries(text, field):
        try:
            values.append(parse_number(entry, names))
        except InputError as exc:
            raise exc.located("--" + field) from None
    return values


def transition(text: str, n: int):
    """``--transition FROM,TO,DURATION[,T0]``: a rest-to-rest move, smooth to order n + 1."""
    from ..engines.references import Transition

    values = numbers(text, "transition")
    if len(values) not in (3, 4):
        raise OptionError("expected FROM,TO,DURATION[,T0]", "--transition", expression=text)
    start, stop, duration, *t0 = values
    if not duration > 0:
        raise OptionError("the duration must be positive", "--transition", expression=text)
    return Transition(start, stop, t0[0] if t0 else 0.0, duration, smoothness=n + 1)


def axis(text: str, option: str, parts: int) -> tuple[str, list[float]]:
    """Parse NAME=a:b[:c] (or NAME=v1,v2,... for --values)."""

    name, sep, rest = text.partition("=")
    if not sep or not name.strip().isidentifier():
        raise OptionError("expected NAME=...", option, expression=text)
    if parts == 0:
        return name.strip(), numbers(rest, option.lstrip("-"))
    pieces = rest.split(":")
    if len(pieces) != parts:
        raise OptionError(f"expected NAME={':'.join(['a', 'b', 'count'][:parts])}", option,
                         expression=text)
    return name.strip(), numbers(",".join(pieces), option.lstrip("-"))


def loop_options(args: argparse.Namespace) -> dict:
    options = dict(t_final=args.t_final, dt=args.dt, h=args.h, controller=args.controller,
                   compensator=args.compensator, u_init=args.u_init,
                   **{k: getattr(args, k) for k in ("u_min", "u_max", "du_max")
                      if getattr(args, k) is not None},
                   stop_at_domain_exit=not args.continue_outside_domain,
                   tolerance=(args.tolerance, args.tolerance_floor))
    gains = numbers(args.gains, "gains")
    if gains is not None:
        options["gains"] = gains
    if args.poles is not None:
        options["poles"] = poles_option(args.poles)
    if args.controller_options:
        options["controller_options"] = assignments(args.controller_options,
                                                     "controller-options")
    return {**options, **sensing_options(args)}


def sensing_options(args: argparse.Namespace) -> dict:
    """``--measured``, ``--observer`` and ``--observer-options`` (those given)."""
    options: dict = {}
    if args.measured:
        options["measured"] = entries(args.measured, "measured")
    if args.observer:
        options["observer"] = args.observer
    if args.observer_options:
        options["observer_options"] = observer_assignments(args.observer_options)
    return options


#: The observer options whose values are names (a parameter's, a state's), not numbers.
NAMED_OBSERVER_OPTIONS = ("parameter", "disturbance")


def observer_assignments(text: str) -> dict:
    """'process_std=1e-2,parameter=g' as {'process_std': 0.01, 'parameter': 'g'}."""
    named, numeric, seen = {}, [], set()
    for entry in entries(text, "observer-options"):
        name, sep, value = entry.partition("=")
        if sep and name.strip() in seen:
            raise OptionError(f"{name.strip()} is given twice", "--observer-options",
                              expression=text)
        seen.add(name.strip())
        if sep and name.strip() in NAMED_OBSERVER_OPTIONS:
            named[name.strip()] = value.strip()
        else:
            numeric.append(entry)
    return {**(assignments(",".join(numeric), "observer-options") if numeric else {}),
            **named}


def noise_option(args: argparse.Namespace, per_channel: bool) -> dict:
    """``--noise STD`` or ``NAME=STD,...`` and ``--noise-seed``, as simulate (a
    ``{"std", "seed"}`` mapping) or a sweep (``noise``, ``noise_seed``) takes them."""
    if args.noise is None:
        return {}
    if "=" in args.noise:
        if not per_channel:
            raise OptionError("noise per channel is for simulate; a sweep takes one standard "
                              "deviation for every channel (or a swept 'noise' axis)",
                              "--noise", expression=args.noise)
        level: dict | float = assignments(args.noise, "noise")
    else:
        given = numbers(args.noise, "noise")
        if len(given) != 1:
            raise OptionError("expected one standard deviation", "--noise",
                              expression=args.noise)
        level = given[0]
    if per_channel:
        return {"noise": {"std": level, "seed": args.noise_seed}}
    return {"noise": level, "noise_seed": args.noise_seed}


def assignments(text: str, field: str) -> dict:
    """'horizon=30,u_max=5' as {'horizon': 30.0, 'u_max': 5.0}."""
    pairs = (axis(entry, f"--{field}", 0) for entry in entries(text, field))
    return {name: values[0] for name, values in pairs}


def poles_option(text: str) -> list:
    try:  # complex() parses '-1+2j' without evaluating anything
        return [complex(p.replace(" ", "")) if "j" in p else numbers(p, "poles")[0]
                for p in entries(text, "poles")]
    except ValueError:
        raise OptionError("poles must be numbers such as -2 or -1+2j", "--poles",
                         expression=text) from None


def sweep_axes(args, system) -> dict:
    values = dict(axis(v, "--values", 0) for v in args.values)
    grid = {name: (a, b, c) for name, (a, b, c) in
            (axis(g, "--grid", 3) for g in args.grid)}
    grid.update(mismatch_axes(args.mismatch, system, grid))
    random = {name: tuple(r) for name, r in (axis(g, "--random", 2) for g in args.random)}
    return dict(values=values, grid=grid, random=random, samples=args.samples, seed=args.seed)


def mismatch_axes(texts, system, grid: dict) -> dict:
    """``--mismatch NAME=LO%:HI%:COUNT``: the plant's parameter NAME from LO to HI per cent
    off its nominal value (the controller keeps the nominal), as a grid axis of its values."""
    nominal = {p.name: v for p, v in system.parameters.items()}
    axes = {}
    for text in texts:
        name, sep, rest = text.partition("=")
        name = name.strip()
        if not sep or name not in nominal:
            raise OptionError(f"expected PARAMETER=lo%:hi%:count with a parameter of the model "
                              f"({', '.join(nominal) or 'it has none'})", "--mismatch",
                              expression=text)
        if name in grid or name in axes:
            raise OptionError(f"{name} is swept twice", "--mismatch", expression=text)
        pieces = rest.replace("%", "").split(":")
        if len(pieces) != 3:
            raise OptionError("expected PARAMETER=lo%:hi%:count", "--mismatch", expression=text)
        low, high, count = numbers(",".join(pieces), "mismatch")
        axes[name] = (nominal[name] * (1 + low / 100), nominal[name] * (1 + high / 100), count)
    return axes
