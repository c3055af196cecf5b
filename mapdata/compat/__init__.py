"""Adapters to the tensor layouts, GT objects and result files of other code bases (MapTR family).

`MapTRInstanceLines` lives in `mapdata.compat.maptr_lines` and is exported here (not from
`mapdata.compat.maptr`, whose module holds the tensor adapter).
"""

from mapdata.compat.maptr_lines import MapTRInstanceLines

__all__ = ["MapTRInstanceLines"]
