"""The shipped job configs (``configs/<stage>/*.yaml``), installed as package data of
``vlink.configs``: :func:`vlink.assets.shipped` finds them from any folder."""
