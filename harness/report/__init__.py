"""The comparison write-up, `python -m harness.report`: every homework part of every scene
rendered by ours and by Mitsuba 3, judged, and written as one static HTML page with
report.json beside it.

    generate   the run: load, estimate, render through the caches, compare, write
    items      one scene's work items (configs, normals image, convergence, the spp
               figure) and tasks
    estimate   how long a run will take, said before it starts
    outputs    the cache of finished items (records and their files)
    html       report.json and index.html from the templates
    bench      Part 2's BVH tables (render seconds with and without it; M rays/s)
    stability  the stiff and extreme cases' tables
    properties the hypothesis intersection properties' section
    plots      the SVG figures

This file imports nothing, so the output cache's code digest of an item does not follow
every module of the package.
"""
