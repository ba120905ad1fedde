"""T-S models: sector bounds (Eqs. 13-22, 61), vertex matrices (Eqs. 26-29, 58-66), case studies, rebuild from a recipe."""
