"""The realism measurements of a store (`vinebench data realism`): what its scans see, and for a
synthetic twin the gap fractions of its scene. They read stores (vinebench.data), a method's
descriptor (vinebench.methods) and the simulator's scenes (vinebench.synth), so they sit above all
three: statistics (per scan, per section), report (the document and its tables)."""
