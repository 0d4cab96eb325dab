"""The viewer's panels in plain words: titles from the config models, words for choices, one
range per control (slider, box and check), and no config key or spec reference on screen.

The first tests read the models and the GUI handles; the browser tests (headless Chromium,
Playwright) read what a person sees in every tab with every folder open.
"""

import math
import re
import shutil
import threading

import pytest
from pydantic import BaseModel

from server.viewer.controls import (
    Choices,
    Range,
    field_bounds,
    option_word,
    plain_message,
)
from server.viewer.gui import ALGORITHM_GROUPS, SWARM_GROUPS
from sim._params import gui_range_of, is_param, param, title_of, toggle_of
from sim.algorithms import get_algorithm, known_algorithms
from sim.config import Config, load_config, preset_names
from sim.mission.config import MissionConfig
from tests.helpers import CHROMIUM, launch_chromium, open_viewer_page, wait_for

SNAKE = re.compile(r"\b[a-z]+_[a-z0-9_]+\b")
SPEC = re.compile(r"spec\s*§", re.IGNORECASE)
DOTTED = re.compile(r"\b[a-z][a-z0-9_]*\.[a-z_][a-z0-9_]*\b")


def plain(text: str) -> list[str]:
    """What in ``text`` is not plain words: snake_case identifiers and spec references."""
    return SNAKE.findall(text) + SPEC.findall(text)


def words_only(text: str) -> list[str]:
    """What in ``text`` is not plain words, dotted config keys (``swarm.v_ref``) included."""
    return plain(text) + DOTTED.findall(text)


def param_models() -> set[type[BaseModel]]:
    """Every model with param fields: Config's and MissionConfig's sections, nested, and the
    parameter models of this package's algorithms."""
    found: set[type[BaseModel]] = set()

    def walk(model: type[BaseModel]) -> None:
        for info in model.model_fields.values():
            kind = info.annotation
            if isinstance(kind, type) and issubclass(kind, BaseModel) and kind not in found:
                found.add(kind)
                walk(kind)

    walk(Config)
    walk(MissionConfig)
    for name in known_algorithms():
        model = get_algorithm(name).params_model
        if model is not None and model.__module__.startswith("sim."):  # not plug-ins
            found.add(model)
    return found


def param_fields(models):
    return [
        (model, name) for model in models for name in model.model_fields if is_param(model, name)
    ]


# ------------------------------------------------------------------------------ the models


def test_every_param_field_of_every_model_has_a_plain_title():
    models = param_models()
    assert len(models) >= 10
    fields = param_fields(models)
    assert len(fields) > 200
    for model, name in fields:
        title = model.model_fields[name].title
        assert title, f"{model.__name__}.{name} has no title"
        assert not plain(title), f"{model.__name__}.{name}: {title!r}"
        assert len(title) <= 60 and title[0].isupper(), f"{model.__name__}.{name}: {title!r}"
        assert model.model_fields[name].description, f"{model.__name__}.{name}"


def test_titles_name_what_a_class_knows():
    swarm = Config.model_fields["swarm"].annotation
    assert title_of(swarm, "v_ref") == "Reference speed"
    assert title_of(swarm, "nb_agents") == "Number of drones"
    assert title_of(swarm, "r") == "Neighbourhood radius"
    assert toggle_of(swarm, "r") == "Limit the neighbourhood radius"
    vasarhelyi = Config.model_fields["vasarhelyi"].annotation
    assert title_of(vasarhelyi, "p_rep") == "Repulsion gain"


def test_optional_numbers_have_a_plain_toggle():
    optional = [int | None, float | None]
    fields = [
        (model, name)
        for model, name in param_fields(param_models())
        if model.model_fields[name].annotation in optional
    ]
    assert len(fields) >= 8
    for model, name in fields:
        toggle = model.model_fields[name].json_schema_extra.get("x-toggle")
        assert toggle == toggle_of(model, name), (model.__name__, name)
        assert not plain(toggle) and len(toggle) <= 40, (model.__name__, name, toggle)


def test_a_title_changes_nothing_in_validation():
    schema = Config.model_json_schema()["$defs"]["SwarmParams"]["properties"]["v_ref"]
    assert schema["title"] == "Reference speed" and schema["description"]
    assert schema["maximum"] == 100 and schema["minimum"] == 0  # the model's bounds
    assert schema["x-gui-range"] == [0.0, 20.0] and schema["x-live"] is True
    assert load_config(None, {"swarm.v_ref": 80}).swarm.v_ref == 80  # presets and REST: as before


def test_a_gui_range_lies_inside_the_bounds_and_holds_every_preset():
    with pytest.raises(ValueError, match="inside"):
        param(1.0, "x", title="X", gt=0, le=10, gui_range=(0.0, 5.0))
    with pytest.raises(ValueError, match="inside"):
        param(1.0, "x", title="X", ge=0, le=10, gui_range=(1.0, 20.0))
    declared = [(m, n) for m, n in param_fields(param_models()) if gui_range_of(m, n)]
    assert len(declared) >= 5
    configs = [load_config(name) for name in preset_names("swarm")] + [Config()]
    for model, name in declared:
        low, high = gui_range_of(model, name)
        bounds = Range(*field_bounds(model.model_fields[name]))
        assert low in bounds and high in bounds, (model.__name__, name)
        section = next(s for s, f in Config.model_fields.items() if f.annotation is model)
        for config in configs:
            value = getattr(getattr(config, section), name)
            assert value is None or low <= value <= high, (config.title, name, value)


def test_every_gui_field_of_the_algorithms_is_placed_in_a_group():
    for section, groups in ALGORITHM_GROUPS.items():
        model = Config.model_fields[section].annotation
        placed = [name for _, names in groups for name in names]
        assert sorted(placed) == sorted(model.model_fields), section
    keys = [key for _, keys in SWARM_GROUPS for key in keys]
    assert len(keys) == len(set(keys))


def test_choices_are_words_and_map_back():
    choices = Choices(["point_mass", "quadcopter"])
    assert choices.words == ["Point mass", "Quadcopter"]
    assert (
        choices.value("Point mass") == "point_mass" and choices.word("quadcopter") == "Quadcopter"
    )
    assert option_word("olfati_saber") == "Olfati-Saber"
    assert option_word("boids") == "Boids"
    twins = Choices(["a_b", "a b"])
    assert len(set(twins.words)) == 2


def test_engine_messages_become_words():
    text = plain_message("swarm.v_ref: Input should be less than or equal to 100")
    assert text == "Reference speed: Input should be less than or equal to 100"
    text = plain_message("swarm: mode 'goal' needs x_goal\nsim.end_time: must be positive")
    assert "'Goal'" in text and "Goal point" in text and "Duration" in text
    text = plain_message("speed 1e6 m/s (olfati_saber); the simulation diverged")
    assert "Olfati-Saber" in text
    assert not plain(plain_message("unknown_thing.some_key and other_word_here"))


# ------------------------------------------------------------------------------ the viewer


def test_every_control_has_a_plain_label_and_plain_choices(viewer):
    controls = viewer.gui.controls
    for handle in controls.handles():
        assert not plain(handle.label), handle.label
        for option in getattr(handle, "options", ()):
            assert not plain(option), (handle.label, option)
    v_ref = controls.controls["swarm.v_ref"].handles[0]
    assert v_ref.label == "Reference speed [m/s]" and v_ref.hint == "Reference (migration) speed"
    assert controls.controls["swarm.max_a"].handles[1].label == "Acceleration limit [m/s²]"
    assert controls.controls["swarm.nb_agents"].handles[0].label == "Number of drones ⟳"
    toggle, number = controls.controls["swarm.r"].handles
    assert toggle.label == "Limit the neighbourhood radius" and number.visible
    for chart in (*viewer.gui.plots.__dict__.values(), *viewer.gui.inspector.__dict__.values()):
        if hasattr(chart, "series"):
            assert not plain(chart.title), chart.title
            assert all(not plain(s["label"]) for s in chart.series), chart.title


def test_every_tooltip_is_words(viewer):
    handles = viewer.server.gui._gui_input_handle_from_uuid.values()  # every panel's widgets
    hints = [h.hint for h in handles if getattr(h, "hint", None)]
    assert len(hints) > 60
    for hint in hints:
        assert not words_only(hint), hint
    controls = viewer.gui.controls.controls
    assert controls["swarm.nb_agents"].handles[0].hint.endswith("· applied by Apply and restart")
    r0_rep = controls["vasarhelyi.r0_rep"].handles[0].hint
    assert r0_rep == "Spring rest length of repulsion/attraction (off: Reference distance)"


def test_a_choice_shown_in_words_applies_its_registry_name(viewer):
    algorithm = viewer.gui.controls.controls["swarm.algorithm"].handles[0]
    assert algorithm.value == "Vasarhelyi" and "Olfati-Saber" in algorithm.options
    algorithm.value = "Olfati-Saber"
    assert wait_for(lambda: viewer.session.config.swarm.algorithm == "olfati_saber")
    dynamics = viewer.gui.controls.controls["swarm.dynamics"].handles[0]
    dynamics.value = "Quadcopter"
    assert viewer.gui.controls.pending == {"swarm.dynamics": "quadcopter"}
    assert wait_for(lambda: "Drone model: Quadcopter" in viewer.gui.pending.content)
    assert not plain(viewer.gui.pending.content)


def test_a_value_outside_the_range_is_refused_never_applied_nor_clipped(viewer):
    controls = viewer.gui.controls
    slider = controls.controls["swarm.v_ref"].handles[0]
    before = viewer.session.config.swarm.v_ref
    generation = viewer.session.status()["generation"]
    assert (slider.min, slider.max) == (0.0, 20.0)
    slider.value = 80.0  # within the model's bounds (100), outside the GUI's range
    notice = controls.last_notice  # what the browser was shown
    assert "Reference speed: 80 m/s is out of range" in notice and "from 0 to 20 m/s" in notice
    assert not plain(notice)
    assert "swarm.v_ref" in controls.last_error
    assert slider.value == before and viewer.session.config.swarm.v_ref == before
    viewer.apply_restart()
    assert wait_for(lambda: viewer.session.status()["generation"] == generation + 1)
    assert viewer.session.config.swarm.v_ref == before  # not 20 after the restart
    # a restart-only box: the same
    drones = controls.controls["swarm.nb_agents"].handles[0]
    drones.value = 60_000
    assert "Number of drones" in controls.last_notice and controls.pending == {}
    assert drones.value == 12


def test_a_value_in_force_beyond_the_gui_range_widens_the_slider(viewer):
    viewer.session.set_params({"swarm.v_ref": 50.0})  # as through the REST API
    slider = viewer.gui.controls.controls["swarm.v_ref"].handles[0]
    assert wait_for(lambda: slider.value == 50.0)
    assert slider.max == 50.0  # shown truthfully, never clipped to 20 by the browser
    slider.value = 10.0
    assert wait_for(lambda: viewer.session.config.swarm.v_ref == 10.0)
    viewer.gui.controls.sync(viewer.session.config)
    assert slider.max == 20.0


def test_a_toggle_switches_an_optional_number_and_shows_it_only_when_on(viewer):
    toggle, number = viewer.gui.controls.controls["swarm.max_v"].handles
    toggle.value = False
    assert wait_for(lambda: viewer.session.config.swarm.max_v is None)
    assert not number.visible
    toggle.value = True
    assert wait_for(lambda: viewer.session.config.swarm.max_v == 7.0)
    assert number.visible


def test_status_and_notifications_are_words(viewer):
    notices = []
    viewer.notify = lambda client, message, **kw: notices.append((kw.get("title"), message))
    assert wait_for(lambda: viewer.gui.status.content.startswith("**Time"))
    assert not plain(viewer.gui.status.content)
    viewer._announce("finished: reached sim.end_time")
    viewer._announce("paused: speed 1e9 m/s (olfati_saber); the simulation diverged")
    viewer._announce("command refused: swarm.nb_agents: Input should be greater than 0")
    assert len(notices) == 3
    for title, message in notices:
        assert not plain(message) and not plain(title or ""), message
    assert "Number of drones" in notices[2][1]


# ------------------------------------------------------------------------------ in a browser

TIMEOUT = 30_000  # ms


@pytest.fixture(scope="module")
def browser():
    if shutil.which(CHROMIUM) is None:
        pytest.skip("needs Debian's chromium")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        yield chromium
        chromium.close()


@pytest.fixture
def page(browser, viewer):
    page = open_viewer_page(browser, viewer.url)
    yield page
    page.close()


def panel_of(page):
    """The control panel: the scroll area holding the tabs."""
    return page.locator(".mantine-ScrollArea-root", has=page.get_by_role("tablist")).last


def open_every_folder(page, panel):
    """Click every closed folder of the shown tab, nested ones as they appear."""
    closed = panel.locator("svg.tabler-icon-chevron-down:visible")
    for _ in range(100):
        if closed.count() == 0:
            return
        closed.first.locator("xpath=..").click()
    raise AssertionError("folders kept closing")


def texts_of_tab(page, panel):
    """The shown tab's visible text, the values in its boxes and the options of its
    dropdowns (each opened and closed again)."""
    found = [panel.inner_text(), panel.text_content() or ""]
    found += panel.locator("input:visible").evaluate_all("els => els.map(e => e.value)")
    for box in panel.locator("input[aria-haspopup]:visible").all():
        box.click()
        options = page.get_by_role("option")
        options.first.wait_for(timeout=TIMEOUT)
        found += options.all_inner_texts()
        page.keyboard.press("Escape")
        options.first.wait_for(state="hidden", timeout=TIMEOUT)
    return found


@pytest.mark.browser
def test_no_panel_text_is_a_config_key_or_a_spec_reference(page):
    panel = panel_of(page)
    tabs = page.get_by_role("tab").all_inner_texts()
    assert {"Swarm", "Algorithm", "View", "Plots", "Replay", "Drone"} <= set(tabs)
    seen = []
    for tab in tabs:
        page.get_by_role("tab", name=tab).click()
        open_every_folder(page, panel)
        for text in texts_of_tab(page, panel):
            assert not plain(text), (tab, plain(text), text[:300])
            seen.append(text)
    everything = "\n".join(seen)
    for words in (
        "Reference speed [m/s]",
        "Limit the neighbourhood radius",
        "Speed limits",
        "Repulsion gain [1/s]",
        "Point mass",
        "Olfati-Saber",
        "Velocity matching (Olfati-Saber)",  # a quirk: the Advanced folder was opened
        "reference distance",  # a plot legend
        "Quadcopter controller test",  # the Drone tab's preset, by its title
    ):
        assert words in everything, words


@pytest.mark.browser
def test_a_tooltip_reads_in_words(page):
    box = (
        page.locator("label", has_text="Reference distance")
        .locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
        .get_by_role("textbox")
    )
    box.hover()
    tooltip = page.get_by_role("tooltip")
    tooltip.wait_for(timeout=TIMEOUT)
    assert tooltip.inner_text() == "Reference inter-agent distance"


@pytest.mark.browser
def test_a_typed_value_outside_the_range_is_refused_in_view(page, viewer):
    before = viewer.session.config.swarm.v_ref
    box = (
        page.locator("label", has_text="Reference speed")
        .locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
        .get_by_role("textbox")
    )
    box.fill("80")
    box.press("Enter")
    notice = page.get_by_text("Reference speed: 80 m/s is out of range", exact=False)
    notice.first.wait_for(timeout=TIMEOUT)
    assert "from 0 to 20 m/s" in notice.first.inner_text()
    assert wait_for(lambda: box.input_value() == f"{before:g}")
    assert viewer.session.config.swarm.v_ref == before
    generation = viewer.session.status()["generation"]
    page.get_by_role("button", name="Apply and restart").click()  # the box loses focus
    assert wait_for(lambda: viewer.session.status()["generation"] == generation + 1)
    assert viewer.session.config.swarm.v_ref == before  # never clipped to 20
    assert math.isclose(float(box.input_value()), before)


def test_a_refresh_between_a_typed_value_and_its_check_does_not_swallow_the_refusal(viewer):
    """The frame loop's refresh (``sync``) may run after a box took a value and before the
    box's callback checked it: it must leave that value to the callback, which refuses it."""
    controls = viewer.gui.controls
    drones = controls.controls["swarm.nb_agents"].handles[0]
    typed = threading.Thread(target=lambda: setattr(drones, "value", 60_000))
    with controls._lock:  # the refresh holds the lock: the callback has to wait
        typed.start()
        assert wait_for(lambda: drones.value == 60_000)  # taken by the box, not yet checked
        controls.sync(viewer.session.config)
        assert drones.value == 60_000  # left to the callback
    typed.join(10)
    assert "Number of drones" in controls.last_notice and controls.pending == {}
    assert drones.value == 12
