"""What a person reads in a browser: the HTML report, its figures, the operator pages' plots and
sections, all from Jinja2 templates in ``templates/`` (autoescaped)."""
