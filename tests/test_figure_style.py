"""Figures that stand alone (issue 23): ``outputs.check_figure`` rejects a figure whose series share
a style, lack a legend entry, or whose reference lines are unlabelled, or which states no setting;
``save_figure`` calls it, so every figure a notebook saves (``make figures``, and the fast runs of
``tests/test_notebooks.py``) is held to it."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from ipmd.experiments import outputs  # noqa: E402


@pytest.fixture
def figure():
    fig, ax = plt.subplots()
    yield fig, ax
    plt.close(fig)


def good(ax):
    """A figure that passes: two series, a band, a reference line, a scatter, a legend, a title."""
    ax.plot([1, 2, 3], [3, 2, 1], color="#0072B2", label="IPMD")
    ax.fill_between([1, 2, 3], [2, 1, 0], [4, 3, 2], color="#0072B2", alpha=0.2)  # its band: exempt
    ax.plot([1, 2, 3], [3, 2, 1], color="#0072B2", ls="--", label="PMD")  # same colour, other line style
    ax.errorbar([1, 2], [1, 1], yerr=0.1, color="#D55E00", marker="o", label="sampled")
    ax.axhline(0.5, color="0.5", lw=0.8, label="f*")
    ax.set_title("thesis mazes, γ = 0.99")
    ax.legend()


def test_a_good_figure_passes(figure):
    fig, ax = figure
    good(ax)
    outputs.check_figure(fig, name="good")


def test_two_series_of_one_style_fail(figure):
    fig, ax = figure
    good(ax)
    ax.plot([1, 2], [0, 1], color="#0072B2", label="aggregated IPMD")  # IPMD's colour and line style
    ax.legend()
    with pytest.raises(ValueError, match=r"figure same does not stand alone:\n- axes 0 \('thesis mazes, γ = 0.99'\): "
                                         r"line 'IPMD' and 'aggregated IPMD' share the style colour #0072b2, line '-'"):
        outputs.check_figure(fig, name="same")


def test_the_same_style_in_two_panels_is_fine():
    fig, (left, right) = plt.subplots(1, 2)
    for ax in (left, right):
        ax.plot([1, 2], [1, 2], color="#0072B2", label="IPMD")
        ax.set_title(f"panel {ax is left}, N = 6")
    left.legend()  # one legend serves both panels
    outputs.check_figure(fig)
    plt.close(fig)


def test_an_unlabelled_series_fails(figure):
    fig, ax = figure
    good(ax)
    ax.plot([1, 2], [0, 1], color="#009E73")
    ax.legend()
    with pytest.raises(ValueError, match=r"unlabelled line \(colour #009e73, line '-', marker 'none'\) has no "
                                         r"legend entry"):
        outputs.check_figure(fig)


def test_a_labelled_series_outside_every_legend_fails(figure):
    fig, ax = figure
    good(ax)
    ax.plot([1, 2], [0, 1], color="#009E73", label="late")  # drawn after the legend
    with pytest.raises(ValueError, match=r"line 'late' \(colour #009e73, line '-', marker 'none'\) has no legend "
                                         r"entry"):
        outputs.check_figure(fig)


def test_a_proxy_legend_entry_in_the_series_style_counts(figure):
    fig, ax = figure
    ax.plot([1, 2], [0, 1], color="#009E73")
    ax.set_title("N = 2")
    fig.legend(handles=[plt.Line2D([], [], color="#009E73")], labels=["IPMD"])
    outputs.check_figure(fig)
    fig.legends[0].remove()
    fig.legend(handles=[plt.Line2D([], [], color="#009E73", ls=":")], labels=["IPMD"])  # the wrong style
    with pytest.raises(ValueError, match="unlabelled line"):
        outputs.check_figure(fig)


def test_a_legend_entry_in_another_style_fails():
    fig, (left, right) = plt.subplots(1, 2)
    left.plot([1, 2], [1, 2], color="#0072B2", label="IPMD")
    right.plot([1, 2], [1, 2], color="#D55E00", label="IPMD")  # the left legend's name, another colour
    left.set_title("γ = 0.9")
    right.set_title("γ = 0.99")
    left.legend()
    with pytest.raises(ValueError, match=r"axes 1 \('γ = 0.99'\): line 'IPMD' is drawn in colour #d55e00, line '-', "
                                         r"marker 'none', its legend entry in colour #0072b2"):
        outputs.check_figure(fig)
    plt.close(fig)


def test_an_unlabelled_reference_line_fails(figure):
    fig, ax = figure
    good(ax)
    ax.axvline(2, color="#CC79A7", lw=0.6)
    ax.legend()
    with pytest.raises(ValueError, match=r"axes 0 \('thesis mazes, γ = 0.99'\): reference line \(colour #cc79a7, "
                                         r"line '-', marker 'none'\) has no label and no legend entry"):
        outputs.check_figure(fig)


def test_reference_lines_of_one_style_need_one_label(figure):
    fig, ax = figure
    good(ax)
    ax.axhline(0.01, color="#CC79A7", ls=":", label="targets 1% and 0.1%")
    ax.axhline(0.001, color="#CC79A7", ls=":")
    ax.legend()
    outputs.check_figure(fig)


def test_a_reference_line_in_a_series_style_fails(figure):
    fig, ax = figure
    good(ax)
    ax.axhline(1, color="#0072B2", label="bound")
    ax.legend()
    with pytest.raises(ValueError, match="reference line 'bound' has the style of series 'IPMD'"):
        outputs.check_figure(fig)


def test_a_missing_title_fails(figure):
    fig, ax = figure
    good(ax)
    ax.set_title("")
    with pytest.raises(ValueError, match="axes 0: no title, and the figure has no suptitle"):
        outputs.check_figure(fig)
    fig.suptitle("thesis mazes, γ = 0.99")  # a suptitle serves every panel
    outputs.check_figure(fig)


def test_a_title_without_the_setting_fails(figure):
    fig, ax = figure
    good(ax)
    ax.set_title("error against iteration")
    with pytest.raises(ValueError, match=r"no title states the setting as 'name = value'.*'error against iteration'"):
        outputs.check_figure(fig)


def test_patches_of_one_colour_are_one_series(figure):
    fig, ax = figure
    for x in range(3):  # three obstacles, one legend entry
        ax.add_patch(Rectangle((x, 0), 0.8, 0.8, color="#D55E00"))
    ax.add_patch(Rectangle((0, 2), 0.8, 0.8, color="#009E73"))
    ax.set(xlim=(0, 4), ylim=(0, 4), title="maze, γ = 0.99")
    ax.legend(handles=[Patch(color="#D55E00", label="obstacle")])
    with pytest.raises(ValueError) as raised:
        outputs.check_figure(fig)
    assert str(raised.value).count("\n- ") == 1, raised.value  # the green square only
    assert "unlabelled patches (patch colour #009e73) has no legend entry in its style" in str(raised.value)
    ax.legend(handles=[Patch(color="#D55E00", label="obstacle"), Patch(color="#009E73", label="goal")])
    outputs.check_figure(fig)


def test_an_image_with_a_colour_bar_is_exempt_but_not_the_marks_on_it(figure):
    fig, ax = figure
    image = ax.imshow([[0, 1], [2, 3]])
    fig.colorbar(image, ax=ax, extend="both", label="value")
    ax.set_title("values, γ = 0.9")
    outputs.check_figure(fig)
    ax.plot([0, 1], [0, 1], "w-")  # a path drawn on the image needs its legend entry
    with pytest.raises(ValueError, match=r"unlabelled line \(colour #ffffff"):
        outputs.check_figure(fig)


def test_save_figure_refuses_a_figure_that_does_not_stand_alone(figure, tmp_path, monkeypatch):
    monkeypatch.setenv("IPMD_FIGURES_DIR", str(tmp_path))
    fig, ax = figure
    ax.plot([1, 2], [1, 2])
    with pytest.raises(ValueError, match="figure bad does not stand alone"):
        outputs.save_figure(fig, "bad")
    assert not list(tmp_path.iterdir())
    ax.plot([1, 2], [1, 2], color="k", label="line")
    ax.lines[0].remove()
    ax.set_title("N = 1")
    ax.legend()
    assert [p.name for p in outputs.save_figure(fig, "good")] == ["good.pdf", "good.png"]


def test_series_styles_are_distinct_and_colour_blind_safe():
    okabe_ito = {"#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7"}
    assert set(outputs.PALETTE) == okabe_ito  # Okabe & Ito (2008), as published
    styles = outputs.series_styles(32)
    assert len({(to_rgb(s["color"]), s["ls"]) for s in styles}) == 32
    assert [s["color"] for s in styles[:8]] == list(outputs.PALETTE)  # colour alone first
    assert outputs.series_styles(0) == []
    fig, ax = plt.subplots()
    for i, style in enumerate(styles):
        ax.plot([0, 1], [i, i], label=f"series {i}", **style)
    ax.set_title("32 series, N = 32")
    ax.legend()
    outputs.check_figure(fig)
    plt.close(fig)


@pytest.mark.parametrize("n, error", [(33, ValueError), (-1, ValueError), (2.0, TypeError), (True, TypeError)])
def test_series_styles_rejects_bad_n(n, error):
    with pytest.raises(error, match="series_styles: n"):
        outputs.series_styles(n)


def test_check_figure_rejects_a_non_figure():
    with pytest.raises(TypeError, match="check_figure: fig must be a matplotlib Figure"):
        outputs.check_figure("figure")
