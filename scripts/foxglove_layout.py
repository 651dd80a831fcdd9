#!/usr/bin/env python3
"""Write docs/foxglove_layout.json: the Foxglove layout of a run (built with foxglove-sdk's layouts).

    python scripts/foxglove_layout.py [--out docs/foxglove_layout.json]

Top row: a 3D panel of the world (frame sm_world), a 3D panel of h (frame sm_encoding) and the
projection panel (frame sm_position, the paper's Fig. 4 right). Bottom row: plots of loss, Q_p and
Q_h from /sm/metrics. Topic names (absolute: a run in the root namespace, as its bag names them) and
frames come from sm_msgs_py.topics, so the layout follows the contract; tests/test_foxglove.py checks that the file in docs/ is what this script writes.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import foxglove.layouts as fl

from sm_msgs_py import topics

OUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json"


def metric_path(key: str) -> str:
    """Foxglove message path of one metric: DiagnosticArray key-values hold numbers as strings."""
    return f'{topics.METRICS.absolute}.status[0].values[:]{{key=="{key}"}}.value'


def three_d(title: str, frame: str, shown: dict[str, fl.BaseRendererTopicSettings]) -> fl.ThreeDeePanel:
    return fl.ThreeDeePanel(title=title, config=fl.ThreeDeeConfig(
        follow_tf=frame, fixed_frame=frame, follow_mode="follow-none", topics=shown,
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=frame, size=20, divisions=20)}))


def plot(title: str, keys: list[str]) -> fl.PlotPanel:
    series = [fl.PlotSeries(value=metric_path(k), label=k, timestamp_method="headerStamp") for k in keys]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True, x_axis_val="timestamp"))


def layout() -> dict:
    world = three_d("world (sm_world)", topics.WORLD_FRAME,
                    {topics.WORLD_MARKERS.absolute: fl.BaseRendererRosMarkerTopicSettings(visible=True)})
    encoding = three_d("h (sm_encoding)", topics.ENCODING_FRAME,
                       {topics.ENCODING_CLOUD.absolute: fl.BaseRendererPointCloudTopicSettings(
                           visible=True, color_mode="rgb", color_field="rgb", point_size=8)})
    projection = three_d("h projected into P, beside p (sm_position)", topics.POSITION_FRAME,
                         {topics.PROJECTION_MARKERS.absolute: fl.BaseRendererRosMarkerTopicSettings(visible=True)})
    top = fl.SplitContainer(direction="row", items=[fl.SplitItem(content=world), fl.SplitItem(content=encoding),
                                                    fl.SplitItem(content=projection)])
    bottom = fl.SplitContainer(direction="row", items=[fl.SplitItem(content=plot("loss", ["loss"])),
                                                       fl.SplitItem(content=plot("Q_p and Q_h", ["Q_p", "Q_h"]))])
    content = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=2, content=top),
                                                           fl.SplitItem(proportion=1, content=bottom)])
    return json.loads(fl.Layout(content=content).to_json())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    args.out.write_text(json.dumps(layout(), indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
