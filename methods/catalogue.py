"""The built-in methods: registry name -> "module:attr" of its MethodEntry."""

ENTRIES: dict[str, str] = {
    "random": "vinebench.methods.random_baseline:ENTRY",
    "scan_context": "vinebench.methods.scan_context:ENTRY",
    "fpfh": "vinebench.methods.fpfh:ENTRY",
    "minkunext": "vinebench.methods.minkowski:MINKUNEXT",
    "minkunext_vine": "vinebench.methods.minkowski:MINKUNEXT_VINE",
    "minkloc3dv2": "vinebench.methods.minkowski:MINKLOC3DV2",
    "pointnetvlad": "vinebench.methods.pointnetvlad:ENTRY",
    "lpdnet": "vinebench.methods.lpdnet:ENTRY",
    "precomputed": "vinebench.methods.precomputed:ENTRY",
}
