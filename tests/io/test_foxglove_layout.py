"""docs/foxglove-layout.json is what the official foxglove-sdk layout types build for uwb's topics (regenerate:
``python -m tests.io.test_foxglove_layout > docs/foxglove-layout.json``), and names topics uwb writes."""

from __future__ import annotations

import json

import pytest

from tests.conftest import REPO

LAYOUT = REPO / "docs" / "foxglove-layout.json"


def build_layout() -> str:
    import foxglove.layouts as fl

    def plot(title: str, *paths: str) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=[fl.PlotSeries(value=p) for p in paths],
                                                              show_legend=True))

    scene = {"/uwb/anchors": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
             "/uwb/pose/T0": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow"),
             "/uwb/path/T0": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
             "/uwb/uncertainty/T0": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
    three_d = fl.ThreeDeePanel(title="uwb scene", config=fl.ThreeDeeConfig(follow_tf="uwb", topics=scene))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=plot("T0 position (m)", "/uwb/pose/T0.pose.position.x",
                                                "/uwb/pose/T0.pose.position.y")),
        fl.SplitItem(proportion=1, content=plot("T0 1-sigma (m)", '/uwb/track{tag=="T0"}.sx',
                                                '/uwb/track{tag=="T0"}.sy')),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(proportion=1, content=plots)]))
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


def test_the_layout_file_is_the_sdk_built_layout():
    pytest.importorskip("foxglove.layouts")
    assert LAYOUT.read_text() == build_layout()


def test_the_layout_names_topics_uwb_writes():
    from uwbcli.io.rangelog import is_uwb_topic

    text = LAYOUT.read_text()
    topics = {t for t in json.loads(text)["content"]["items"][0]["content"]["config"]["topics"]}
    assert topics and all(is_uwb_topic(t) for t in topics)
    assert '/uwb/pose/T0.pose.position.x' in text


if __name__ == "__main__":
    print(build_layout(), end="")
