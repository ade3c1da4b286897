"""Speed measurements of orbit-env; each writes its figures as JSON. Not tests."""
