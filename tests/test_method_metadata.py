"""Method metadata on the classes: display names, table groups and ranks, what the run selects from them
(--all-methods, --ablations) and how the report orders rows from the store's table."""
from __future__ import annotations

from typing import ClassVar

import pytest

from baselines.itd3 import ITD3
from coin_sumo.bench.run import methods_in_groups
from coin_sumo.methods.base import ABLATION_GROUPS, TABLE_GROUPS, ContractError, method_info, validate_method_class
from coin_sumo.methods.registry import get_method, registered_names
from coin_sumo.report.data import MethodTable

#: the paper's names, written out by hand from its tables (Table 1 rows, Table 2, the appendix)
PAPER = {
    "ippo": ("IPPO", "table1"), "mfpo": ("MFPO", "table1"), "cppo": ("CPPO", "table1"), "copo": ("CoPO", "table1"),
    "itd3": ("ITD3", "table1"), "traco": ("TraCo", "table1"), "coin": ("COIN", "table1"),
    "coin-no-gat": ("COIN w/o GAT", "ablation"), "coin-no-vae": ("COIN w/o VAE", "ablation"),
    "coin-no-vae-gat": ("COIN w/o VAE+GAT", "ablation"), "coin-attn-local": ("COIN (attention)", "appendix_local"),
    "coin-sparse-graph": ("COIN (sparse graph)", "appendix_graph"), "coin-gcn": ("COIN (GCN)", "appendix_encoder"),
    "coin-sage": ("COIN (GraphSAGE)", "appendix_encoder"), "coin-no-baseline": ("COIN w/o baseline", "extra"),
}
TABLE1_ROWS = ["ippo", "mfpo", "cppo", "copo", "itd3", "traco", "coin"]  # the paper's Table 1, top to bottom


def test_every_builtin_says_its_name_and_table():
    assert set(PAPER) <= set(registered_names())
    for name, (display, group) in PAPER.items():
        info = method_info(get_method(name))
        assert (info["display_name"], info["table_group"]) == (display, group), name


def test_all_methods_and_ablations_come_from_the_classes():
    assert methods_in_groups(("table1",)) == ["coin", *TABLE1_ROWS[:-1]]  # COIN first, then Table 1's order
    assert ["coin", *methods_in_groups(ABLATION_GROUPS)] == [
        "coin", "coin-no-gat", "coin-no-vae", "coin-no-vae-gat", "coin-attn-local", "coin-sparse-graph", "coin-gcn",
        "coin-sage"]


def test_report_order_is_the_papers_from_the_table():
    info = {n: method_info(get_method(n)) for n in PAPER}
    table = MethodTable(list(TABLE_GROUPS), info)
    shuffled = ["coin-sage", "plugin-b", "coin", "itd3", "coin-no-baseline", "ippo", "plugin-a", "coin-no-gat",
                "traco", "mfpo", "copo", "cppo"]
    assert table.order(shuffled) == ["ippo", "mfpo", "cppo", "copo", "itd3", "traco", "coin", "coin-no-gat",
                                     "coin-sage", "coin-no-baseline", "plugin-b", "plugin-a"]
    assert table.in_group("appendix_encoder") == ["coin-gcn", "coin-sage"]
    assert table.display_name("coin-no-vae") == "COIN w/o VAE" and table.display_name("plugin-a") == "plugin-a"
    assert MethodTable().order(["b", "a"]) == ["b", "a"]  # an old store: the run's order


def test_metadata_is_not_inherited_and_a_bad_group_is_one_line():
    class Mine(ITD3):
        name: ClassVar[str] = "mine"

    assert method_info(Mine) == {"display_name": "mine", "table_group": "extra", "table_rank": 1000}

    class Typo(ITD3):
        name: ClassVar[str] = "typo"
        table_group: ClassVar[str] = "tabel1"

    with pytest.raises(ContractError, match="'table_group' as one of table1") as err:
        validate_method_class(Typo)
    assert "\n" not in str(err.value)
