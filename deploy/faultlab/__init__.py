"""The fault lab (`snake faults`): test hosts in network namespaces, injected faults, what the system did."""
