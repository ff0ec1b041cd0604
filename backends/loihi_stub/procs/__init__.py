"""Lava processes of this backend (imports lava: import only from `backends.loihi_stub.graph`).

Lava's compiler searches a process's folder for its models by executing every module there,
so this package holds nothing but `processes.py`; the graph builder maps each process instance
to its model explicitly (`exception_proc_model_map`), which skips that search.
"""
