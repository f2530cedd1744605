"""Robot hockey with the 7-DoF arm (thesis Sec. 2.5.5, Fig. 2.12, Table 2.4)."""
