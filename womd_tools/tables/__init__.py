"""Parquet tables: one explicit ``pyarrow`` schema per table, and their writers."""
