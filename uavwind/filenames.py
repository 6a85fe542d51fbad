"""Names of the files of an optimum's directory (``uavwind optimize --out``): written by
``results.optimum``, read back by the strategies that fly an optimum (``dynamic_soaring``)."""

OPTIMUM_ZARR = "optimum.zarr"
OPTIMUM_JSON = "optimum.json"
