from taxons.core.methods import METHODS
from taxons.io.figures import METHOD_COLOURS, display_name, method_of, method_styles


def test_every_method_has_its_own_colour_in_every_figure():
    assert set(METHOD_COLOURS) == set(METHODS)
    assert len(set(METHOD_COLOURS.values())) == len(METHOD_COLOURS)
    # the colour follows the method whatever else a report puts beside it
    alone = method_styles(["nt"])
    mixed = method_styles(["taxons", "kuka-norm:taxons", "nt", "ns"])
    assert alone["nt"] == mixed["nt"]
    assert mixed["taxons"][0] == mixed["kuka-norm:taxons"][0] == METHOD_COLOURS["taxons"]
    assert mixed["taxons"][1] != mixed["kuka-norm:taxons"][1]


def test_display_names():
    assert [display_name(m) for m in ("taxons", "taxo-n", "nt", "ns")] == [
        "TAXONS",
        "TAXO-N",
        "NT",
        "NS",
    ]
    assert display_name("kuka-norm:taxons") == "TAXONS (kuka-norm)"
    assert method_of("ant:ns") == "ns" and method_of("rs") == "rs"


def test_contact_sheet_scales_and_labels_each_frame():
    import numpy as np

    from taxons.io.figures import contact_sheet

    frames = np.full((5, 64, 64, 3), 200, np.uint8)
    plain = contact_sheet(frames)
    assert plain.shape == (2 * 64 + 2, 3 * 64 + 2 * 2, 3)
    big = contact_sheet(frames, labels=[f"#{i} g0" for i in range(5)], scale=2)
    assert big.shape == (2 * (128 + 11) + 2, 3 * 128 + 2 * 2, 3)
    # the frames are copied at twice the size, and each label is written under its frame
    assert (big[:128, :128] == 200).all()
    strip = big[128 : 128 + 11, :128]
    assert (strip < 100).any() and (big[128 : 128 + 11, 3 * 128 :] == 255).all()


def test_a_long_heatmap_title_stays_inside_the_figure_and_off_the_colour_bar(
    tmp_path, saved_figures
):
    import numpy as np

    from taxons.io.figures import heatmap_figure

    heatmap_figure(
        positions=np.random.default_rng(0).uniform(0.1, 1.1, (50, 2)),
        bounds=np.array([[0.1, 1.1], [-0.45, 0.45]]),
        grid=50,
        environment="kuka",
        title="kuka-full-episode-and-more: TAXONS seed 0 after 400 generations, coverage 38.1%",
        path=tmp_path / "heatmap.png",
    )
    fig = saved_figures["heatmap.png"]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()
    heat, bar = fig.axes
    title = heat.title.get_window_extent(renderer)
    page = fig.bbox
    assert page.x0 <= title.x0 and title.x1 <= page.x1 and title.y1 <= page.y1
    assert title.x1 < bar.get_window_extent(renderer).x0


def test_a_comparison_s_box_labels_do_not_overlap(tmp_path, saved_figures):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from taxons.io.figures import final_figure

    methods = ["kuka-full-episode:nt", "kuka-full-episode:taxons", "kuka:nt", "kuka:taxons"]
    finals = {m: [(30.0 + i, 0)] for i, m in enumerate(methods)}
    final_figure(tmp_path, "border-stop", methods, finals, generations=400)
    fig = saved_figures["border-stop-final.png"]
    renderer = FigureCanvasAgg(fig).get_renderer()
    boxes = [t.get_window_extent(renderer) for t in fig.axes[0].get_xticklabels()]
    assert len(boxes) == 4
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 < right.x0, (left, right)
