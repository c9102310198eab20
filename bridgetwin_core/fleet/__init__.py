"""A bridge stock: twin and evaluate hundreds of bridges, here or on a Dask cluster.

The fleet sits at the command-line layer (it imports loading, fit, ifc and evaluation).  Modules:

* :mod:`.inputs`  -- the command-line inputs as :class:`~.inputs.BridgeInput` (one per bridge),
  their fingerprints and the resume key;
* :mod:`.step`    -- the one per-bridge step (load, twin, IFC, reports, QA picture), shared by
  ``bridgetwin batch`` and the Blender batch script;
* :mod:`.isolate` -- one bridge in its own child process, with a time limit;
* :mod:`.engine`  -- the bridges on a Dask cluster (a local one by default), progress, interrupts;
* :mod:`.qa`      -- the QA picture; :mod:`.summary` -- summary.csv / .json / index.html.
"""
