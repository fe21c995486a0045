"""One screen per PLC page: Auto (F1), Manual (F2), Parameters (F3), Monitoring (F4)."""
