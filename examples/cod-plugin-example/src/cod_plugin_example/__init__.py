"""An example COD plugin: a non-learned BEV clustering detector (``bev-cluster``)."""
