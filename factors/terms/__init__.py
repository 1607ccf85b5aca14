"""Condition terms (elevation, temperature, statics, plates): their checks and likelihood-ratio tests
(``fit``) and the automatic choice by cross-validated prediction (``selection``, ``terms: auto``)."""
