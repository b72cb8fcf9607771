# The standard scenario with badly mounted wheels: true skews within +-10 deg.
name: large-skews
description: standard, true skews within +-10 deg.
skew_max_deg: 10.0
