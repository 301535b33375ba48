"""Fleet-level assets: the DuckDB catalog of views over the lake."""

import dagster as dg

from assets.mission import TABLE_ASSETS
from resources import LakeResource


# deps, not inputs: the catalog is views over the lake's files, it loads no table itself
@dg.asset(group_name="fleet", kinds={"duckdb"}, pool="catalog", deps=TABLE_ASSETS)
def fleet_catalog(context: dg.AssetExecutionContext, lake: LakeResource):
    """``<lake>/fleet.duckdb``: a view per table over the Parquet lake and the fleet duty-cycle
    views. Rebuilt in a temp file and renamed into place; in the ``catalog`` pool (limit 1), so only
    one process ever writes it. Readers open it read-only."""
    stats = lake.refresh_catalog()
    return dg.MaterializeResult(metadata={k: (dg.MetadataValue.json(v) if isinstance(v, dict | list)
                                              else dg.MetadataValue.text(str(v))) for k, v in stats.items()})
