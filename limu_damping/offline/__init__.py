"""The offline tools over bags: process, evaluate, plots, report, fault events and the fault suite."""
