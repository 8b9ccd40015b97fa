"""The bus: LCM with faults and authentication, network namespaces, channel names, the message classes."""
