"""Search: the undetected-target map (``docs/search.md``)."""

from jaxmtt.search.map import (
    PlanWindow,
    SearchGrid,
    cell_centres,
    cell_of,
    fuse_maps,
    initial_map,
    look_cells,
    look_map,
    open_fraction,
    plan_window,
    predict_map,
    return_lost,
    search_cost_weight,
    search_grid,
    view_fraction,
    window_size,
)

__all__ = [
    "PlanWindow",
    "SearchGrid",
    "cell_centres",
    "cell_of",
    "fuse_maps",
    "initial_map",
    "look_cells",
    "look_map",
    "open_fraction",
    "plan_window",
    "predict_map",
    "return_lost",
    "search_cost_weight",
    "search_grid",
    "view_fraction",
    "window_size",
]
