"""Parameters: the declaration type, the one table collected from every module's declarations
(served to MAVLink and the docs), and the configuration a scenario gives them."""
