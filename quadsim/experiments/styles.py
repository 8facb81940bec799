"""How each controller looks in every figure of compare, envelope and sweep: its colour and line style."""

from __future__ import annotations

CONTROLLER_COLOURS = {
    "ftc": "tab:blue",
    "ftc_practical": "tab:green",
    "nominal": "tab:brown",
    "model_based": "0.35",
    "realloc": "tab:purple",
    "ftc_realloc": "tab:orange",
}
#: the compensated controllers' line styles where each quadrotor has its own colour (the û estimates)
COMPENSATED_STYLES = {"ftc": "-", "ftc_practical": "--", "ftc_realloc": ":"}
_PLUGIN_COLOURS = ("tab:cyan", "tab:olive", "tab:pink", "tab:gray")
#: dashed, so that model_based stays visible where it equals nominal (controller.policy = model)
CONTROLLER_STYLES = {"ftc": "-", "ftc_practical": "-", "nominal": "-", "model_based": "--", "realloc": "-", "ftc_realloc": "-."}


def controller_colour(name: str) -> str:
    """A controller's colour in every figure (plug-ins get one from a spare palette, stable per name)."""
    if name in CONTROLLER_COLOURS:
        return CONTROLLER_COLOURS[name]
    return _PLUGIN_COLOURS[sum(map(ord, name)) % len(_PLUGIN_COLOURS)]


def controller_style(name: str) -> str:
    """A controller's line style (a plug-in's: dashed)."""
    return CONTROLLER_STYLES.get(name, "--")
