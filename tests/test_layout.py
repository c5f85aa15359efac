"""viewer/foxglove_layout.json against the panel types and settings keys the viewers really read.

Lichtblick (and Foxglove) ignore an unknown panel setting silently and show an unknown panel type as "Unknown
panel type", so a mistake in the layout only shows as "no effect". The tables below are what Lichtblick
v1.28.1 reads (paths relative to ``packages/suite-base/src/``); :func:`problems` checks a layout against them
and against the episode file's topics and schemas (:mod:`rig.io.topics`).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from rig.io import topics

LAYOUT = Path(__file__).resolve().parents[1] / "viewer" / "foxglove_layout.json"

# panels/index.ts (getBuiltin): the registered panel types; the Log panel keeps its legacy name "RosOut"
# (panels/Log/index.tsx), "Tab" is util/constants.ts TAB_PANEL_TYPE
PANEL_TYPES = {"3D", "Image", "RosOut", "RawMessages", "RawMessagesVirtual", "Plot", "StateTransitions", "Indicator",
               "Gauge", "Table", "PieChart", "Publish", "CallService", "Teleop", "map", "Parameters",
               "DiagnosticStatusPanel", "DiagnosticSummary", "TopicGraph", "SourceInfo", "GlobalVariableSliderPanel",
               "NodePlayground", "Tab", "PlaybackPerformance"}
# context/CurrentLayoutContext/actions.ts LayoutData (savedProps: the deprecated name of configById)
LAYOUT_KEYS = {"configById", "layout", "globalVariables", "playbackConfig", "userNodes", "version", "savedProps"}
ANY_PANEL_KEYS = {"lichtblickPanelTitle"}                          # PANEL_TITLE_CONFIG_KEY
# panels/ThreeDeeRender/IRenderer.ts RendererConfig (the 3D and Image panels), camera.ts CameraState
RENDERER_KEYS = {"cameraState", "followMode", "followTf", "scene", "transforms", "topics", "layers", "publish",
                 "imageMode"}
CAMERA_KEYS = {"distance", "perspective", "phi", "target", "targetOffset", "targetOrientation", "thetaOffset",
               "fovy", "near", "far"}
FOLLOW_MODES = {"follow-pose", "follow-position", "follow-none"}
SCENE_KEYS = {"enableStats", "backgroundColor", "labelScaleFactor", "ignoreColladaUpAxis", "meshUpAxis",
              "mainLightMode", "directionalLightIntensity", "hemisphereLightIntensity", "transforms", "syncCamera",
              "topicsVisible"}
SCENE_TRANSFORMS_KEYS = {"editable", "showLabel", "labelSize", "axisScale", "lineWidth", "lineColor",
                         "enablePreloading", "maxPreloadMessages"}
FRAME_KEYS = {"visible", "frameLocked", "xyzOffset", "rpyCoefficient"}     # settings.ts LayerSettingsTransform
PUBLISH_KEYS = {"type", "poseTopic", "pointTopic", "poseEstimateTopic", "poseEstimateXDeviation",
                "poseEstimateYDeviation", "poseEstimateThetaDeviation"}
# renderables/colorMode.ts ColorModeSettings
COLOR_MODE_KEYS = {"colorMode", "flatColor", "colorField", "gradient", "colorMap", "explicitAlpha", "minValue",
                   "maxValue"}
COLOR_MODES = {"flat", "gradient", "colormap", "rgb", "rgba", "rgba-fields"}
BASE = {"visible", "frameLocked"}                                  # settings.ts BaseSettings
# per-topic settings by schema: settings.ts LayerSettingsEntity, renderables/pointExtensionUtils.ts and
# PointClouds.ts, Poses.ts LayerSettingsPose, PoseArrays.ts, Images.ts LayerSettingsImage, Cameras.ts
TOPIC_KEYS = {
    "foxglove.SceneUpdate": BASE | {"showOutlines", "color", "selectedIdVariable"},
    "foxglove.PointCloud": BASE | COLOR_MODE_KEYS | {"pointSize", "pointShape", "decayTime", "stixelsEnabled",
                                                     "colorFieldComputed"},
    "foxglove.PoseInFrame": BASE | {"type", "axisScale", "arrowScale", "color", "showCovariance", "covarianceColor"},
    "foxglove.PosesInFrame": BASE | {"type", "axisScale", "arrowScale", "lineWidth", "gradient"},
    "foxglove.RawImage": BASE | {"cameraInfoTopic", "distance", "planarProjectionFactor", "color"},
    "foxglove.CompressedImage": BASE | {"cameraInfoTopic", "distance", "planarProjectionFactor", "color"},
    "foxglove.CameraCalibration": BASE | {"distance", "planarProjectionFactor", "width", "color"},
}
# renderables/Grids.ts LayerSettingsGrid (+ CustomLayerSettings)
GRID_KEYS = BASE | {"instanceId", "layerId", "label", "order", "frameId", "size", "divisions", "lineWidth", "color",
                    "position", "rotation"}
IMAGE_MODE_KEYS = COLOR_MODE_KEYS | {"imageTopic", "calibrationTopic", "annotations", "synchronize", "rotation",
                                     "brightness", "contrast", "flipHorizontal", "flipVertical"}
LOG_KEYS = {"searchTerms", "minLogLevel", "topicToRender", "nameFilter"}          # panels/Log/types.ts Config
LOG_SCHEMAS = {"foxglove.Log", "foxglove_msgs/Log", "foxglove_msgs/msg/Log", "rosgraph_msgs/Log",
               "rcl_interfaces/msg/Log"}
RAW_KEYS = {"diffEnabled", "diffMethod", "diffTopicPath", "expansion", "showFullMessageForDiff", "topicPath",
            "fontSize"}                                          # panels/RawMessagesCommon/types.ts
IMAGE_SCHEMAS = {"foxglove.RawImage", "foxglove.CompressedImage"}
AXIS_LENGTH_M = 0.2        # renderables/Axis.ts: scene.transforms.axisScale multiplies it; a pose's axisScale IS it
# the topics a 3D panel only draws when visible is true (transforms are always subscribed)
DRAWN = {topics.TOPIC_SCENE, topics.TOPIC_POINTS, topics.TOPIC_CANDIDATES, topics.TOPIC_SELECTED}


def _unknown(where: str, cfg: dict, allowed: set[str]) -> list[str]:
    return [f"{where}: unknown key {k!r}" for k in sorted(set(cfg) - allowed)]


def _leaves(node, where="layout") -> list[str]:
    if isinstance(node, str):
        return [node]
    problems = _unknown(where, node, {"direction", "first", "second", "splitPercentage"})
    if problems or node.get("direction") not in ("row", "column"):
        raise ValueError(problems or [f"{where}: direction {node.get('direction')!r}"])
    return _leaves(node["first"], where + ".first") + _leaves(node["second"], where + ".second")


def _topic_problems(pid: str, topic: str, settings: dict, image_panel: bool) -> list[str]:
    """A renderer panel's settings of one topic."""
    schema = topics.TOPICS.get(topic)
    where = f"{pid}.topics[{topic}]"
    if schema is None:
        return [f"{where}: not a topic of the episode file"]
    if schema == "foxglove.FrameTransforms":
        return [f"{where}: transforms are always subscribed; settings of a transform topic do nothing"]
    out = _unknown(where, settings, TOPIC_KEYS.get(schema, BASE))
    if "colorMode" in settings and settings["colorMode"] not in COLOR_MODES:
        out.append(f"{where}.colorMode: {settings['colorMode']!r}")
    if settings.get("pointShape", "circle") not in ("circle", "square"):
        out.append(f"{where}.pointShape: {settings['pointShape']!r}")
    if schema == "foxglove.PoseInFrame" and settings.get("axisScale", AXIS_LENGTH_M) > 0.5:
        out.append(f"{where}.axisScale = {settings['axisScale']}: the axis length in metres")
    if not image_panel and topic in DRAWN and settings.get("visible") is not True:
        out.append(f"{where}: not drawn unless visible is true")
    return out


def _image_mode_problems(pid: str, mode: dict, image_panel: bool) -> list[str]:
    """A renderer panel's image mode: an Image panel's image and calibration topics and its colour mode."""
    out = _unknown(f"{pid}.imageMode", mode, IMAGE_MODE_KEYS)
    if image_panel:
        image, calib = mode.get("imageTopic"), mode.get("calibrationTopic")
        if topics.TOPICS.get(image) not in IMAGE_SCHEMAS:
            out.append(f"{pid}.imageMode.imageTopic {image!r} is not an image topic")
        if topics.TOPICS.get(calib) != "foxglove.CameraCalibration":
            out.append(f"{pid}.imageMode.calibrationTopic {calib!r} is not a calibration topic")
        if mode.get("colorMode") not in (None, "gradient", "colormap"):
            out.append(f"{pid}.imageMode.colorMode {mode['colorMode']!r}: single-channel images take gradient or "
                       f"colormap only")
    return out


def _renderer_problems(pid: str, cfg: dict, image_panel: bool) -> list[str]:
    out = _unknown(pid, cfg, RENDERER_KEYS | ANY_PANEL_KEYS)
    out += _unknown(f"{pid}.cameraState", cfg.get("cameraState", {}), CAMERA_KEYS)
    if "followMode" in cfg and cfg["followMode"] not in FOLLOW_MODES:
        out.append(f"{pid}.followMode: {cfg['followMode']!r}")
    scene = cfg.get("scene", {})
    out += _unknown(f"{pid}.scene", scene, SCENE_KEYS)
    out += _unknown(f"{pid}.scene.transforms", scene.get("transforms", {}), SCENE_TRANSFORMS_KEYS)
    out += _unknown(f"{pid}.publish", cfg.get("publish", {}), PUBLISH_KEYS)
    for key, frame in cfg.get("transforms", {}).items():
        if not key.startswith("frame:"):
            out.append(f"{pid}.transforms: key {key!r} is not 'frame:<id>'")
        out += _unknown(f"{pid}.transforms[{key}]", frame, FRAME_KEYS)
    for topic, settings in cfg.get("topics", {}).items():
        out += _topic_problems(pid, topic, settings, image_panel)
    for lid, layer in cfg.get("layers", {}).items():
        if layer.get("layerId") != "foxglove.Grid":
            out.append(f"{pid}.layers[{lid}]: layerId {layer.get('layerId')!r} is not a known layer")
            continue
        out += _unknown(f"{pid}.layers[{lid}]", layer, GRID_KEYS)
    return out + _image_mode_problems(pid, cfg.get("imageMode", {}), image_panel)


def problems(layout: dict) -> list[str]:
    """Everything in ``layout`` that Lichtblick would not read, or read differently than meant."""
    out = _unknown("layout", layout, LAYOUT_KEYS)
    configs = layout.get("configById")
    if not isinstance(configs, dict) or not isinstance(layout.get("globalVariables"), dict):
        return out + ["layout: configById and globalVariables must be objects (util/layout.ts validateLayoutData)"]
    if not isinstance(layout.get("playbackConfig", {}).get("speed"), (int, float)):
        out.append("layout.playbackConfig.speed must be a number")
    try:
        leaves = _leaves(layout["layout"])
    except ValueError as e:
        return out + e.args[0]
    out += [f"layout: panel {p!r} has no config" for p in leaves if p not in configs]
    out += [f"configById: {p!r} is not in the layout" for p in configs if p not in leaves]
    for pid, cfg in configs.items():
        kind = pid.split("!")[0]                         # util/layout.ts getPanelTypeFromId
        if kind not in PANEL_TYPES:
            out.append(f"{pid}: panel type {kind!r} is not registered (\"Unknown panel type\")")
        elif kind in ("3D", "Image"):
            out += _renderer_problems(pid, cfg, image_panel=kind == "Image")
        elif kind == "RosOut":
            out += _unknown(pid, cfg, LOG_KEYS | ANY_PANEL_KEYS)
            if topics.TOPICS.get(cfg.get("topicToRender")) not in LOG_SCHEMAS:
                out.append(f"{pid}.topicToRender {cfg.get('topicToRender')!r} is not a log topic")
        elif kind == "RawMessages":
            out += _unknown(pid, cfg, RAW_KEYS | ANY_PANEL_KEYS)
            if cfg.get("topicPath", "").split(".")[0] not in topics.TOPICS:
                out.append(f"{pid}.topicPath {cfg.get('topicPath')!r} is not a topic of the episode file")
            if cfg.get("diffMethod", "custom") not in ("custom", "previous message"):
                out.append(f"{pid}.diffMethod {cfg['diffMethod']!r}")
    return out


@pytest.fixture(scope="module")
def layout() -> dict:
    return json.loads(LAYOUT.read_text())


def test_layout_has_no_key_the_viewers_do_not_read(layout):
    assert problems(layout) == []


def test_layout_shows_every_part_of_an_episode(layout):
    cfg = layout["configById"]
    kinds = sorted(p.split("!")[0] for p in cfg)
    assert kinds == ["3D", "Image", "Image", "RawMessages", "RosOut"]
    three_d = next(c for p, c in cfg.items() if p.startswith("3D!"))
    assert three_d["followTf"] == topics.ROOT_FRAME
    assert DRAWN <= set(three_d["topics"])
    assert {c["imageMode"]["imageTopic"] for p, c in cfg.items() if p.startswith("Image!")} == \
        {topics.TOPIC_COLOR, topics.TOPIC_DEPTH}
    assert next(c for p, c in cfg.items() if p.startswith("RosOut!"))["topicToRender"] == topics.TOPIC_PHASE
    assert next(c for p, c in cfg.items() if p.startswith("RawMessages!"))["topicPath"] == topics.TOPIC_RESULT
    # frame axes of 5 cm (0.2 m x axisScale) and the executed grasp's axes at gripper size, in a 0.4 m workspace
    assert AXIS_LENGTH_M * three_d["scene"]["transforms"]["axisScale"] == pytest.approx(0.05)
    assert 0.05 <= three_d["topics"][topics.TOPIC_SELECTED]["axisScale"] <= 0.2
    # the whole transform history is loaded, so a seek backwards keeps every frame; the image panels too (they
    # render in the optical frame, and without it Lichtblick recommends it: ThreeDeeRender.tsx, the
    # "transform-preload" panel alert)
    assert all(c["scene"]["transforms"]["enablePreloading"] is True for p, c in cfg.items()
               if p.startswith(("3D!", "Image!")))
    # the candidates keep their own colours: a topic colour would paint them all alike
    assert "color" not in three_d["topics"][topics.TOPIC_CANDIDATES]


def test_depth_colormap_settings_apply_to_the_depth_encoding(layout):
    # panels/ThreeDeeRender/renderables/Images/decodeImage.ts: 16UC1 honours colormap and minValue/maxValue in
    # raw units (mm here); 32FC1 would ignore them
    depth = next(c for c in layout["configById"].values()
                 if c.get("imageMode", {}).get("imageTopic") == topics.TOPIC_DEPTH)["imageMode"]
    assert depth["colorMode"] == "colormap" and 0 < depth["maxValue"] <= 65535
    import mujoco

    from rig.episode.streams import EpisodeStreams
    from rig.io.episode_messages import EpisodeEncoder
    fields = {f: None for f in EpisodeStreams.__dataclass_fields__}
    fields.update(start_ns=0, body_names=["world"], tf_times_s=[], tf_xpos=[], tf_xquat=[], phases=[], record={},
                  config_toml="", sites=(), record_updates=[], depth_mm=np.zeros((2, 3), np.uint16), image_time_s=0.0)
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    (topic, _, payload), = EpisodeEncoder(model).group("images", EpisodeStreams(**fields))
    assert topic == topics.TOPIC_DEPTH and b"16UC1" in payload


def test_grid_is_off_every_horizontal_surface(layout, rig_scene):
    """Lines exactly in the plane of a surface z-fight with it (flicker); 1 mm above the table top is enough at
    the view's depth resolution."""
    import mujoco
    grid = next(layer for layer in next(c for p, c in layout["configById"].items() if p.startswith("3D!"))
                ["layers"].values() if layer["layerId"] == "foxglove.Grid")
    assert grid["frameId"] == topics.ROOT_FRAME and grid["rotation"] == [0, 0, 0]
    m = rig_scene.model
    tops = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != 0:
            continue
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            tops.append(float(m.geom_pos[g][2]))
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            tops += [float(m.geom_pos[g][2] + s * m.geom_size[g][2]) for s in (-1, 1)]
    assert min(tops) < -0.5 and max(tops) == pytest.approx(0.0)          # the floor and the table top
    z = grid["position"][2]
    assert np.min(np.abs(np.array(tops) - z)) >= 0.0005


def test_the_checker_finds_the_mistakes_it_is_for(layout):
    bad = copy.deepcopy(layout)
    cfg = bad["configById"]
    cfg["Log!phase"] = cfg.pop("RosOut!phase")
    bad["layout"] = json.loads(json.dumps(bad["layout"]).replace("RosOut!phase", "Log!phase"))
    three_d = cfg["3D!rig"]
    three_d["scene"]["transforms"] = {"showLabel": False, "axisSize": 0.05}
    three_d["topics"]["/grasp/selected"]["axisScale"] = 1.5
    three_d["topics"]["/tf"] = {"visible": True}
    three_d["topics"]["/scene"]["visible"] = False
    three_d["topics"]["/scan/points"]["colorMode"] = "rgba-packed"
    cfg["Image!depth"]["imageMode"]["calibrationTopic"] = "/camera/depth/image"
    cfg["RawMessages!result"]["topicPath"] = "/episode/results"
    found = "\n".join(problems(bad))
    for text in ("'Log' is not registered", "scene.transforms: unknown key 'axisSize'",
                 "/grasp/selected].axisScale = 1.5", "topics[/tf]: transforms are always subscribed",
                 "topics[/scene]: not drawn", "colorMode: 'rgba-packed'", "is not a calibration topic",
                 "'/episode/results' is not a topic"):
        assert text in found, text
