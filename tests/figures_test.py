from taxons.figures import METHOD_COLOURS, display_name, method_of, method_styles
from taxons.methods import METHODS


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
