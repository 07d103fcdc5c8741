import control as ct
import numpy as np
import pytest

from pmctl import block_edges, closed_loop, plot_block_diagram


def test_edges_are_the_papers_figure_2():
    edges = block_edges(closed_loop("pbcndo"))
    assert edges == {
        ("reference", "pbc"): ["x_ref", "v_ref", "a_ref"],
        ("plant", "pbc"): ["x", "v"],
        ("ndo", "pbc"): ["d_hat"],
        ("pbc", "plant"): ["P"],
        ("friction", "plant"): ["d"],
        ("plant", "friction"): ["v"],
        ("plant", "error"): ["x"],
        ("reference", "error"): ["x_ref"],
        ("plant", "ndo"): ["x", "v"],
        ("reference", "ndo"): ["x_ref", "v_ref", "a_ref"],
        ("pbc", "ndo"): ["P"],
    }


def test_external_inputs_are_edges_too():
    edges = block_edges(closed_loop("pbc"))
    assert edges[("<input>", "pbc")] == ["d_hat"]


def test_a_user_loop_is_drawn_with_every_connection():
    plant = ct.nlsys(lambda t, x, u, p: np.array([x[1], u[0] - x[0]]), None, inputs=["u"],
                     outputs=["y", "ydot"], states=2, name="mass")
    ctrl = ct.nlsys(None, lambda t, x, u, p: np.array([-3.0 * u[0] - u[1]]), inputs=["y", "ydot"],
                    outputs=["u"], name="pd")
    loop = ct.interconnect([plant, ctrl], connections=[["pd.y", "mass.y"],
                                                       ["pd.ydot", "mass.ydot"],
                                                       ["mass.u", "pd.u"]],
                           outlist=["mass.y"], outputs=["y"], name="user")
    assert block_edges(loop) == {("mass", "pd"): ["y", "ydot"], ("pd", "mass"): ["u"]}
    texts = {t.get_text() for t in plot_block_diagram(loop).axes[0].texts}
    assert {"mass", "pd", "y, ydot", "u"} <= texts


def test_scaled_connections_show_their_gain():
    src = ct.nlsys(None, lambda t, x, u, p: np.array([1.0]), inputs=[], outputs=["s"], name="src")
    dst = ct.nlsys(None, lambda t, x, u, p: u, inputs=["s"], outputs=["o"], name="dst")
    loop = ct.interconnect([src, dst], connections=[["dst.s", "-src.s"]], outlist=["dst.o"],
                           outputs=["o"])
    assert block_edges(loop) == {("src", "dst"): ["-1*s"]}


def test_a_single_block_is_rejected():
    with pytest.raises(ValueError, match="is not an interconnect"):
        block_edges(ct.nlsys(None, lambda t, x, u, p: u, inputs=1, outputs=1, name="one"))
