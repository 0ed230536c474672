"""`hsi-render view`: a static site to look at a rendered dataset before training on it
(site.py builds it; static/ holds the page's own scripts and styles)."""
