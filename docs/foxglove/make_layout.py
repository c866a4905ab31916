"""Writes flock-layout.json, the Foxglove layout for flock's recordings and live view.

Run from anywhere: python3 docs/foxglove/make_layout.py [FOLLOWERS] (default 4). Standard
library only. The file is a layout as Foxglove exports it (configById and a mosaic of panel
ids), so Foxglove's Layouts menu imports it from file. recording's tests check that every
topic and field it names is one flock writes.
"""
import json
import sys
from pathlib import Path

COLOURS = ["#e69f00", "#56b4e9", "#009e73", "#d55e00", "#cc79a7", "#0072b2", "#f0e442", "#999999"]


def series(path, label, colour):
    return {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label, "color": colour}


def plot(title, paths, y_label=None):
    c = {
        "foxglovePanelTitle": title,
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }
    if y_label:
        c["yAxisLabel"] = y_label
    return c


def per_follower(field, followers):
    return [
        series(f"/follower/{i}/station.{field}", f"follower {i}", COLOURS[(i - 1) % len(COLOURS)])
        for i in range(1, followers + 1)
    ]


def column(ids):
    """A vertical stack of panels, each an equal share of the height."""
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": column(ids[1:]), "direction": "column", "splitPercentage": round(100 / len(ids), 3)}


def layout(followers):
    config = {}
    config["3D!flock"] = {
        "foxglovePanelTitle": "flock (top view, following the leader)",
        "followTf": "uav0",
        "followMode": "follow-position",
        "cameraState": {
            "perspective": False,
            "distance": 400,
            "phi": 0,
            "thetaOffset": 90,
            "target": [0, 0, 0],
            "targetOffset": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.5,
            "far": 5000,
        },
        "scene": {"transforms": {"showLabel": False, "axisScale": 8}},
        "transforms": {},
        "topics": {
            "/scene": {"visible": True},
            "/poses": {"visible": False},
        },
        "layers": {
            "grid": {
                "layerId": "foxglove.Grid",
                "visible": True,
                "frameId": "world",
                "size": 2000,
                "divisions": 40,
                "lineWidth": 1,
                "color": "#248eff40",
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point"},
    }
    config["Plot!rho"] = plot("rho (m): distance to the leader, band 40-65 m", per_follower("rho_m", followers))
    config["Plot!g"] = plot("g: reward of the step (Eq. 5)", per_follower("g", followers))
    config["Plot!z3"] = plot("z3 (deg): heading relative to the leader", per_follower("z3_deg", followers))
    config["Plot!losses"] = plot(
        "learner: losses",
        [
            series("/learner/metrics.critic_loss", "critic_loss", COLOURS[0]),
            series("/learner/metrics.actor_loss", "actor_loss", COLOURS[1]),
            series("/learner/metrics.td_abs_mean", "td_abs_mean", COLOURS[2]),
        ],
    )
    config["Plot!episode_g"] = plot(
        "learner: episode return and TD variance",
        [
            series("/learner/metrics.episode_g", "episode_g", COLOURS[0]),
            series("/learner/metrics.td_variance", "td_variance", COLOURS[1]),
        ],
    )
    config["Plot!progress"] = plot(
        "learner: progress",
        [
            series("/learner/metrics.updates", "updates", COLOURS[0]),
            series("/learner/metrics.transitions", "transitions", COLOURS[1]),
            series("/learner/metrics.policy_lag", "policy_lag", COLOURS[2]),
            series("/learner/metrics.rejected", "rejected", COLOURS[3]),
        ],
    )
    config["Plot!nearest"] = plot(
        "one plane: nearest other UAV (m)",
        per_follower("nearest_m", followers)
        + [series("/flock/separation.min_pair_m", "smallest pair distance over the period", "#444444")],
    )
    config["Plot!collisions"] = plot(
        "one plane: collisions so far",
        [series("/flock/separation.collisions", "collisions", COLOURS[3])],
    )
    config["Tab!series"] = {
        "activeTabIdx": 0,
        "tabs": [
            {"title": "station keeping", "layout": column(["Plot!rho", "Plot!g", "Plot!z3"])},
            {"title": "learner", "layout": column(["Plot!losses", "Plot!episode_g", "Plot!progress"])},
            {"title": "separation (same_altitude)", "layout": column(["Plot!nearest", "Plot!collisions"])},
        ],
    }
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1},
        "layout": {"first": "3D!flock", "second": "Tab!series", "direction": "row", "splitPercentage": 55},
    }


if __name__ == "__main__":
    followers = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    out = Path(__file__).with_name("flock-layout.json")
    out.write_text(json.dumps(layout(followers), indent=2) + "\n")
    print(out)
