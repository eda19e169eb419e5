"""The bus side: python-can plug-ins of the bench (the fault layer, interface "faults")."""
