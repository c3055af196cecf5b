"""Argoverse 2: frames, map records, the batched GT rules, and the converter (`CONVERTER`)."""

from mapdata.converters.av2.converter import Av2Converter, Av2LogTask

CONVERTER = Av2Converter

__all__ = ["CONVERTER", "Av2Converter", "Av2LogTask"]
