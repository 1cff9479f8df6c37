"""`vinebench report`: the paper's tables and figures and the leaderboard, regenerated from result
records. A pure function of the records: the same records give the same files, byte for byte.

inputs      the records and latency benchmarks under the results folders, bad files set aside
aggregate   the numbers of a cell (a record, one of its splits, one descriptor prefix), with the
            bootstrap interval: the one place any number of a table or the leaderboard comes from
paper       the seed paper's published tables (package data in paper/)
tables      the tables, as plain rows; render writes them as Markdown, LaTeX and CSV
style       one colour and marker per method, one colour per dataset, readable protocol names
figures     heatmaps, Recall@N curves, twin against paper and latency, with matplotlib
summary     what the numbers are: coverage, rank agreement, twin hardness, training budget
seeds       the training-seed spread of a cell, and which gaps between methods are differences
budget      the budget study's table and figure (test Recall@1 against training clouds)
vineyard    per zone protocol: top-1 outcomes, loop closure, radius sweep, strata, failure maps
leaderboard the method x protocol standings and the static page reports/index.html
build       all of it into the output folder
"""

# What --only and --format accept (here, so that the command line lists them without importing
# the report's modules).
PARTS = ("backbones", "params", "dimensionality", "prefixes", "design", "months", "packages",
         "seeds", "budget", "latency", "records", "curves", "vineyard", "leaderboard")
FORMATS = ("md", "tex", "csv", "html", "png", "pdf")
