"""The drive core on an emulated Cortex-M4: its test board (C), and the tools around it.

- :mod:`firmware_proto.target.stack`: worst-case stack depth from ``-fstack-usage`` and
  the call graph (``-fcallgraph-info``), with the linked image's disassembly for what the
  compiler did not see (library helpers such as the 64-bit division).
- :mod:`firmware_proto.target.emulator`: builds the image, runs it on QEMU and the same
  replay on the host, and reads the instruction counts the board measured.
- :mod:`hil.testing.cspscript`: the scripted CSP run of one drive, recorded
  from the CAN master's own bring-up and cycles.
- :mod:`lab.bench.firmware`: the ``firmware`` section of ``stewart-hil bench``.
"""
