"""The wire protocol between the laptop and the strut board: its one schema and test vectors."""
