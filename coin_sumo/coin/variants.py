"""COIN's ablations (paper Table 2) and appendix variants: the same :class:`COIN` class, other defaults.

Each variant is a thin registered subclass whose ``Config`` only changes the structural switches
(``local``, ``graph``, ``graph_radius``, ``baseline``); all training code is COIN's. Each also says
how the report shows it (``display_name``, ``table_group``: the table of COIN's comparisons it is in,
``table_rank``: its row there); these are never inherited from COIN (see ``Method``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from coin_sumo.coin.coin import COIN, COINConfig


@dataclass
class COINNoGATConfig(COINConfig):
    """COIN without the GAT: node features are mean-pooled over present agents."""

    graph: str = "mean"  #: no graph: masked mean of the node MLP's features


@dataclass
class COINNoVAEConfig(COINConfig):
    """COIN without the CVAE: GAT nodes are [s_j, a_j] only, no ELBO."""

    local: str = "none"  #: no local interaction module


@dataclass
class COINNoVAEGATConfig(COINConfig):
    """COIN without the CVAE and without the GAT."""

    local: str = "none"  #: no local interaction module
    graph: str = "mean"  #: no graph: masked mean pooling


@dataclass
class COINAttnLocalConfig(COINConfig):
    """COIN with attention-based pairwise fusion in place of the CVAE."""

    local: str = "attn"  #: z_ij = softmax_j(q_i . k_j) v_j, trained by the critic loss only


@dataclass
class COINSparseGraphConfig(COINConfig):
    """COIN on a 40 m radius graph instead of the fully connected one."""

    graph_radius: float = 40.0  #: edges only between agents within this many metres


@dataclass
class COINGCNConfig(COINConfig):
    """COIN with a 2-layer GCN in place of the GAT."""

    graph: str = "gcn"  #: symmetric-normalised graph convolution with self loops


@dataclass
class COINSAGEConfig(COINConfig):
    """COIN with a 2-layer GraphSAGE (mean aggregator) in place of the GAT."""

    graph: str = "sage"  #: W_self h_i + W_nei mean of the neighbours


@dataclass
class COINNoBaselineConfig(COINConfig):
    """COIN with Eq. 12 without the counterfactual baseline V^b (V^b is still trained, Eq. 10)."""

    baseline: bool = False  #: the actor loss is -(Q^I_1 + Q^G_1); V^b does not enter it


class COINNoGAT(COIN):
    name: ClassVar[str] = "coin-no-gat"
    summary: ClassVar[str] = "COIN ablation: no GAT (mean pooling over agents)"
    Config: ClassVar[type] = COINNoGATConfig
    display_name: ClassVar[str] = "COIN w/o GAT"
    table_group: ClassVar[str] = "ablation"
    table_rank: ClassVar[int] = 0  #: row 1 of the paper's Table 2


class COINNoVAE(COIN):
    name: ClassVar[str] = "coin-no-vae"
    summary: ClassVar[str] = "COIN ablation: no CVAE latents"
    Config: ClassVar[type] = COINNoVAEConfig
    display_name: ClassVar[str] = "COIN w/o VAE"
    table_group: ClassVar[str] = "ablation"
    table_rank: ClassVar[int] = 1  #: row 2 of the paper's Table 2


class COINNoVAEGAT(COIN):
    name: ClassVar[str] = "coin-no-vae-gat"
    summary: ClassVar[str] = "COIN ablation: neither CVAE nor GAT"
    Config: ClassVar[type] = COINNoVAEGATConfig
    display_name: ClassVar[str] = "COIN w/o VAE+GAT"
    table_group: ClassVar[str] = "ablation"
    table_rank: ClassVar[int] = 2  #: row 3 of the paper's Table 2 (COIN itself is the last)


class COINAttnLocal(COIN):
    name: ClassVar[str] = "coin-attn-local"
    summary: ClassVar[str] = "COIN variant: attention-based pairwise fusion instead of the CVAE"
    Config: ClassVar[type] = COINAttnLocalConfig
    display_name: ClassVar[str] = "COIN (attention)"
    table_group: ClassVar[str] = "appendix_local"
    table_rank: ClassVar[int] = 0  #: after COIN, as in the appendix


class COINSparseGraph(COIN):
    name: ClassVar[str] = "coin-sparse-graph"
    summary: ClassVar[str] = "COIN variant: 40 m radius graph instead of all agents"
    Config: ClassVar[type] = COINSparseGraphConfig
    display_name: ClassVar[str] = "COIN (sparse graph)"
    table_group: ClassVar[str] = "appendix_graph"
    table_rank: ClassVar[int] = 0  #: after COIN, as in the appendix


class COINGCN(COIN):
    name: ClassVar[str] = "coin-gcn"
    summary: ClassVar[str] = "COIN variant: GCN instead of GAT"
    Config: ClassVar[type] = COINGCNConfig
    display_name: ClassVar[str] = "COIN (GCN)"
    table_group: ClassVar[str] = "appendix_encoder"
    table_rank: ClassVar[int] = 0  #: after COIN, as in the appendix


class COINSAGE(COIN):
    name: ClassVar[str] = "coin-sage"
    summary: ClassVar[str] = "COIN variant: GraphSAGE instead of GAT"
    Config: ClassVar[type] = COINSAGEConfig
    display_name: ClassVar[str] = "COIN (GraphSAGE)"
    table_group: ClassVar[str] = "appendix_encoder"
    table_rank: ClassVar[int] = 1  #: after COIN and the GCN


class COINNoBaseline(COIN):
    name: ClassVar[str] = "coin-no-baseline"
    summary: ClassVar[str] = "COIN variant: actor loss without the counterfactual baseline V^b"
    Config: ClassVar[type] = COINNoBaselineConfig
    display_name: ClassVar[str] = "COIN w/o baseline"
    table_group: ClassVar[str] = "extra"
    table_rank: ClassVar[int] = 0  #: not in the paper: first of the extra rows


#: registry name -> class, in the order of the paper's tables (then coin-no-baseline, not in the paper)
VARIANTS: dict[str, type[COIN]] = {c.name: c for c in (COIN, COINNoGAT, COINNoVAE, COINNoVAEGAT, COINAttnLocal,
                                                      COINSparseGraph, COINGCN, COINSAGE, COINNoBaseline)}

__all__ = ["VARIANTS", "COINAttnLocal", "COINGCN", "COINNoBaseline", "COINNoGAT", "COINNoVAE", "COINNoVAEGAT", "COINSAGE",
           "COINSparseGraph"]
