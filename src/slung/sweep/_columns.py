"""The trial table's metric columns: a run's nested metrics as flat ``a.b.c`` names."""

#: Metrics that are timings, left out of the trial table (they differ from run to run).
TIMING = {"wall_time", "compile_time", "real_time_factor", "steps_per_s"}

def flatten(metrics: dict, prefix: str = "") -> dict:
    """Nested metrics as flat columns ``a.b.c`` (lists as ``a[i]``); timings left out."""
    out = {}
    for k, v in metrics.items():
        if not prefix and k in TIMING | {"status", "t_fail"}:
            continue
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                if isinstance(x, dict):
                    out.update(flatten(x, f"{name}[{i}]."))
                else:
                    out[f"{name}[{i}]"] = x
        else:
            out[name] = v
    return out
