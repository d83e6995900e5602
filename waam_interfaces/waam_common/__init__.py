"""Helpers shared by the WAAM nodes: declared parameters, QoS profiles, stamps, main()."""
