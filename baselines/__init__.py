"""Reference controllers and analysis tools for maglev-gym (source: Michail et al.)."""
