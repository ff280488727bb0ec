"""The CiA 402 master over python-can: the ``can`` backend."""
