"""Engines that evaluate a scheme's law: the block diagram
(``hybrid_drake.diagrams.MakeHybridController``, for analysis and proof)
and the fused tick (``hybrid_drake.engines.fused``, for simulation)."""

ENGINES = ("blocks", "fused")


def check_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose blocks or fused")
    return engine
