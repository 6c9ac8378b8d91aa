# Every number printed in Tables 1 and 2 of the two replicated papers, one entry per table cell,
# plus the places where a paper disagrees with itself. Read by replication/report/published.py.
#
# Entry fields
#   id           unique key, referenced by contradictions
#   paper        "000" or "001" (see papers:)
#   table        1 or 2, as numbered in the paper
#   row, column  the cell's row and column, in short labels of our own
#   quantity     rms | average_rms | n_features | time_s
#   value        the number as printed (a float or int)
#   printed      the same number as a string, so trailing zeros (precision) survive YAML
#   unit         "unspecified (read as rms_ln)" | seconds | count
#   cue          our variant name (replication/features/cues.py)
#   environment  our environment name (forest | campus | forest_campus | indoor), RMS rows only
#   source       where in the paper the number is printed
#   note         anything a reader of the report should know about this cell
#   text_base    feature counts only: the base-energy count the paper's own text gives for this
#                cue; the text states features = 19 x base
#
# claims: the papers' conclusions the report checks (see "claims:" below for its fields).
# test134: published numbers of later methods on Make3D's Train400 -> Test134 benchmark, each
#          with the repository file it was read from (see "test134:" below).

papers:
  "000":
    short_title: "Improved filter approach (Canny vs Nevatia-Babu)"
    title: "Improved Filter Approach for Estimating Depth from Monocular Images"
    authors: "not given in the extracted text"
    file: "000_b5c8af98481e9665.txt"
    cues: [saxena_nb, canny]
    environments: [forest, campus, forest_campus, indoor]
  "001":
    short_title: "Optimizing monocular cues (haze vs texture)"
    title: "Optimizing Monocular Cues for Depth Estimation from Outdoor Images"
    authors: "A. Venkatraman, S. Mahadik; IJERA 3(6), 2013, pp. 2036-2041"
    file: "001_27a4c827c574c911.txt"
    cues: [haze, texture_energy, texture_gradient]
    environments: [forest, campus, forest_campus]

# The variants the harness runs. base = base energies per patch (features = 19 x base).
variants:
  saxena_nb: {label: "Nevatia-Babu (Saxena [1])", base: 34, papers: ["000"]}
  canny: {label: "Canny", base: 24, papers: ["000"]}
  haze: {label: "Haze", base: 4, papers: ["001"]}
  texture_energy: {label: "Texture energy", base: 18, papers: ["001"]}
  texture_gradient: {label: "Texture gradient", base: 12, papers: ["001"]}
  baseline: {label: "Baseline (row bias only)", base: 0, papers: []}

environments:
  forest: "Forest"
  campus: "Campus"
  forest_campus: "Forest & Campus"
  indoor: "Indoor"
  all: "All test images"

entries:
  # ---------------------------------------------------------------- paper 000, Table 1
  - {id: 000-T1-forest-saxena_nb, paper: "000", table: 1, row: Forest, column: Nevatia-Babu,
     quantity: rms, value: 1.1035, printed: "1.1035", unit: "unspecified (read as rms_ln)",
     cue: saxena_nb, environment: forest, source: "paper 000, Table 1",
     note: "baseline [1] = Saxena et al. with six Nevatia-Babu filters"}
  - {id: 000-T1-forest-canny, paper: "000", table: 1, row: Forest, column: Canny,
     quantity: rms, value: 1.0365, printed: "1.0365", unit: "unspecified (read as rms_ln)",
     cue: canny, environment: forest, source: "paper 000, Table 1", note: ""}
  - {id: 000-T1-campus-saxena_nb, paper: "000", table: 1, row: Campus, column: Nevatia-Babu,
     quantity: rms, value: 0.6367, printed: "0.6367", unit: "unspecified (read as rms_ln)",
     cue: saxena_nb, environment: campus, source: "paper 000, Table 1", note: ""}
  - {id: 000-T1-campus-canny, paper: "000", table: 1, row: Campus, column: Canny,
     quantity: rms, value: 0.5968, printed: "0.5968", unit: "unspecified (read as rms_ln)",
     cue: canny, environment: campus, source: "paper 000, Table 1", note: ""}
  - {id: 000-T1-forest_campus-saxena_nb, paper: "000", table: 1, row: "Forest & Campus",
     column: Nevatia-Babu, quantity: rms, value: 0.6254, printed: "0.6254",
     unit: "unspecified (read as rms_ln)", cue: saxena_nb, environment: forest_campus,
     source: "paper 000, Table 1",
     note: "below both the Forest and the Campus value; see contradictions"}
  - {id: 000-T1-forest_campus-canny, paper: "000", table: 1, row: "Forest & Campus",
     column: Canny, quantity: rms, value: 0.4386, printed: "0.4386",
     unit: "unspecified (read as rms_ln)", cue: canny, environment: forest_campus,
     source: "paper 000, Table 1",
     note: "below both the Forest and the Campus value; see contradictions"}
  - {id: 000-T1-indoor-saxena_nb, paper: "000", table: 1, row: Indoor, column: Nevatia-Babu,
     quantity: rms, value: 1.234, printed: "1.234", unit: "unspecified (read as rms_ln)",
     cue: saxena_nb, environment: indoor, source: "paper 000, Table 1",
     note: "printed with 3 decimals where the other rows have 4; see contradictions (Indoor)"}
  - {id: 000-T1-indoor-canny, paper: "000", table: 1, row: Indoor, column: Canny,
     quantity: rms, value: 1.220, printed: "1.220", unit: "unspecified (read as rms_ln)",
     cue: canny, environment: indoor, source: "paper 000, Table 1",
     note: "printed with 3 decimals where the other rows have 4; see contradictions (Indoor)"}
  # ---------------------------------------------------------------- paper 000, Table 2
  - {id: 000-T2-average_rms-saxena_nb, paper: "000", table: 2, row: "Average RMS error",
     column: Nevatia-Babu, quantity: average_rms, value: 0.899, printed: "0.899",
     unit: "unspecified (read as rms_ln)", cue: saxena_nb, source: "paper 000, Table 2",
     note: "mean of the four Table 1 values is 0.8999"}
  - {id: 000-T2-average_rms-canny, paper: "000", table: 2, row: "Average RMS error",
     column: Canny, quantity: average_rms, value: 0.8229, printed: "0.8229",
     unit: "unspecified (read as rms_ln)", cue: canny, source: "paper 000, Table 2",
     note: "mean of the four Table 1 values is 0.822975"}
  - {id: 000-T2-n_features-saxena_nb, paper: "000", table: 2, row: "Set of features",
     column: Nevatia-Babu, quantity: n_features, value: 646, printed: "646", unit: count,
     cue: saxena_nb, text_base: 34, source: "paper 000, Table 2 (text of section 2.2: 34 x 19)",
     note: ""}
  - {id: 000-T2-n_features-canny, paper: "000", table: 2, row: "Set of features",
     column: Canny, quantity: n_features, value: 456, printed: "456", unit: count, cue: canny,
     text_base: 24, source: "paper 000, Table 2 (text of section 2.2: 24 x 19)", note: ""}
  - {id: 000-T2-time_s-saxena_nb, paper: "000", table: 2, row: "Computation time",
     column: Nevatia-Babu, quantity: time_s, value: 44, printed: "44", unit: seconds,
     cue: saxena_nb, source: "paper 000, Table 2 and section 3.2",
     note: "'total computation time'; the paper names neither the machine nor what is timed"}
  - {id: 000-T2-time_s-canny, paper: "000", table: 2, row: "Computation time",
     column: Canny, quantity: time_s, value: 24, printed: "24", unit: seconds, cue: canny,
     source: "paper 000, Table 2 and section 3.2",
     note: "'total computation time'; the paper names neither the machine nor what is timed"}
  # ---------------------------------------------------------------- paper 001, Table 1
  - {id: 001-T1-forest-haze, paper: "001", table: 1, row: Haze, column: Forest,
     quantity: rms, value: 0.774, printed: "0.774", unit: "unspecified (read as rms_ln)",
     cue: haze, environment: forest, source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-campus-haze, paper: "001", table: 1, row: Haze, column: Campus,
     quantity: rms, value: 0.824, printed: "0.824", unit: "unspecified (read as rms_ln)",
     cue: haze, environment: campus, source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-forest_campus-haze, paper: "001", table: 1, row: Haze,
     column: "Forest & campus (combined)", quantity: rms, value: 0.853, printed: "0.853",
     unit: "unspecified (read as rms_ln)", cue: haze, environment: forest_campus,
     source: "paper 001, Table 1",
     note: "above both the Forest and the Campus value; see contradictions"}
  - {id: 001-T1-forest-texture_energy, paper: "001", table: 1, row: "Texture energy",
     column: Forest, quantity: rms, value: 0.886, printed: "0.886",
     unit: "unspecified (read as rms_ln)", cue: texture_energy, environment: forest,
     source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-campus-texture_energy, paper: "001", table: 1, row: "Texture energy",
     column: Campus, quantity: rms, value: 0.840, printed: "0.840",
     unit: "unspecified (read as rms_ln)", cue: texture_energy, environment: campus,
     source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-forest_campus-texture_energy, paper: "001", table: 1, row: "Texture energy",
     column: "Forest & campus (combined)", quantity: rms, value: 0.876, printed: "0.876",
     unit: "unspecified (read as rms_ln)", cue: texture_energy, environment: forest_campus,
     source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-forest-texture_gradient, paper: "001", table: 1, row: "Texture gradient",
     column: Forest, quantity: rms, value: 0.894, printed: "0.894",
     unit: "unspecified (read as rms_ln)", cue: texture_gradient, environment: forest,
     source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-campus-texture_gradient, paper: "001", table: 1, row: "Texture gradient",
     column: Campus, quantity: rms, value: 0.889, printed: "0.889",
     unit: "unspecified (read as rms_ln)", cue: texture_gradient, environment: campus,
     source: "paper 001, Table 1", note: ""}
  - {id: 001-T1-forest_campus-texture_gradient, paper: "001", table: 1,
     row: "Texture gradient", column: "Forest & campus (combined)", quantity: rms,
     value: 0.894, printed: "0.894", unit: "unspecified (read as rms_ln)",
     cue: texture_gradient, environment: forest_campus, source: "paper 001, Table 1", note: ""}
  # ---------------------------------------------------------------- paper 001, Table 2 (as printed)
  - {id: 001-T2-average_rms-haze, paper: "001", table: 2, row: Haze, column: "Average RMS error",
     quantity: average_rms, value: 0.817, printed: "0.817",
     unit: "unspecified (read as rms_ln)", cue: haze, source: "paper 001, Table 2",
     note: "mean of the three Table 1 values is 0.817"}
  - {id: 001-T2-average_rms-texture_energy, paper: "001", table: 2, row: "Texture energy",
     column: "Average RMS error", quantity: average_rms, value: 0.867, printed: "0.867",
     unit: "unspecified (read as rms_ln)", cue: texture_energy, source: "paper 001, Table 2",
     note: "mean of the three Table 1 values is 0.8673"}
  - {id: 001-T2-average_rms-texture_gradient, paper: "001", table: 2, row: "Texture gradient",
     column: "Average RMS error", quantity: average_rms, value: 0.892, printed: "0.892",
     unit: "unspecified (read as rms_ln)", cue: texture_gradient, source: "paper 001, Table 2",
     note: "mean of the three Table 1 values is 0.8923"}
  - {id: 001-T2-time_s-haze, paper: "001", table: 2, row: Haze, column: "Computation time",
     quantity: time_s, value: 9.89, printed: "9.89", unit: seconds, cue: haze,
     source: "paper 001, Table 2",
     note: "the text of section 3.2 gives 9.8 s; see contradictions"}
  - {id: 001-T2-time_s-texture_energy, paper: "001", table: 2, row: "Texture energy",
     column: "Computation time", quantity: time_s, value: 29.4, printed: "29.4", unit: seconds,
     cue: texture_energy, source: "paper 001, Table 2",
     note: "as printed; the text gives 29.4 s to texture gradient; see contradictions"}
  - {id: 001-T2-time_s-texture_gradient, paper: "001", table: 2, row: "Texture gradient",
     column: "Computation time", quantity: time_s, value: 44.1, printed: "44.1", unit: seconds,
     cue: texture_gradient, source: "paper 001, Table 2",
     note: "as printed; the text gives 44.1 s to texture energy; see contradictions"}
  - {id: 001-T2-n_features-haze, paper: "001", table: 2, row: Haze, column: "Set of features",
     quantity: n_features, value: 76, printed: "76", unit: count, cue: haze, text_base: 4,
     source: "paper 001, Table 2 (section 2.2: 19 x 4)", note: ""}
  - {id: 001-T2-n_features-texture_energy, paper: "001", table: 2, row: "Texture energy",
     column: "Set of features", quantity: n_features, value: 228, printed: "228", unit: count,
     cue: texture_energy, text_base: 18,
     source: "paper 001, Table 2 (section 2.2: 19 x 18 = 342)",
     note: "as printed; section 2.2 derives 342 for texture energy; see contradictions"}
  - {id: 001-T2-n_features-texture_gradient, paper: "001", table: 2, row: "Texture gradient",
     column: "Set of features", quantity: n_features, value: 342, printed: "342", unit: count,
     cue: texture_gradient, text_base: 12,
     source: "paper 001, Table 2 (section 2.2: 19 x 12 = 228)",
     note: "as printed; section 2.2 derives 228 for texture gradient; see contradictions"}

# Places where a paper contradicts itself (or the data set). The printed values above are kept
# as printed; the report shows these beside them. kind is used by the tests.
contradictions:
  - id: 001-table2-swapped-cells
    paper: "001"
    kind: swapped_cells
    entries: [001-T2-n_features-texture_energy, 001-T2-n_features-texture_gradient,
              001-T2-time_s-texture_energy, 001-T2-time_s-texture_gradient]
    text: >-
      Table 2 prints texture energy with 228 features / 29.4 s and texture gradient with
      342 / 44.1 s. Section 2.2 derives 19 x 18 = 342 features for texture energy (9 Laws masks)
      and 19 x 12 = 228 for texture gradient (6 Nevatia-Babu masks); section 3.2 names 228 and
      342 for texture gradient and texture energy respectively and gives the times as 29.4 s
      (texture gradient) and 44.1 s (texture energy). The feature and time cells of these two
      rows appear swapped; the average RMS cells agree with Table 1 and are not swapped.
    text_reading:
      texture_energy: {n_features: 342, time_s: 44.1}
      texture_gradient: {n_features: 228, time_s: 29.4}
  - id: 001-haze-time
    paper: "001"
    kind: text_vs_table
    entries: [001-T2-time_s-haze]
    text: "Section 3.2 gives the haze computation time as 9.8 s, Table 2 as 9.89 s."
    text_value: 9.8
  - id: 000-indoor
    paper: "000"
    kind: data_description
    entries: [000-T1-indoor-saxena_nb, 000-T1-indoor-canny]
    text: >-
      Table 1 has an Indoor row, but section 3.2 says the test images show forests and campus
      areas only (section 3.1 does mention indoor images). Make3D's Train400 set, the 400 images
      both papers use, is almost entirely outdoor, and the companion paper 001 describes the same
      400 images as forests, campus and roadside. The Indoor rows are also printed with 3
      decimals where the others have 4.
  - id: 000-forest-campus-below-parts
    paper: "000"
    kind: combined_outside_parts
    entries: [000-T1-forest_campus-saxena_nb, 000-T1-forest_campus-canny]
    text: >-
      The "Forest & Campus" error (Canny 0.4386, Nevatia-Babu 0.6254) is lower than the Forest
      and the Campus error alone. An RMS pooled over the union of two test subsets must lie
      between the RMS of the two subsets, so this row cannot be the union of the Forest and
      Campus rows; the paper does not say what else it is.
  - id: 001-haze-combined-above-parts
    paper: "001"
    kind: combined_outside_parts
    entries: [001-T1-forest_campus-haze]
    text: >-
      Haze's "Forest & campus (combined)" error 0.853 is higher than both its Forest (0.774)
      and Campus (0.824) error; as for paper 000, a pooled RMS over the union of the two
      subsets would lie between them. Texture energy and texture gradient are consistent with
      a union.
  - id: 000-average-truncated
    paper: "000"
    kind: average_precision
    entries: [000-T2-average_rms-saxena_nb, 000-T2-average_rms-canny]
    text: >-
      Table 2's average RMS errors are the means of the Table 1 rows (0.8999 and 0.822975)
      cut off, not rounded: rounded to the printed precision they would be 0.900 and 0.8230.
      Paper 001's three averages agree with its Table 1 after rounding.

# The papers' claims, as checks. Fields:
#   id       unique key
#   paper    "000" | "001"
#   kind     rms_lower      better has a lower per-image rms_ln than each of others, in every
#                           environment of the paper (paired over the test images)
#            feature_counts better and others have exactly the Table 2 feature counts
#            fewer_features better has fewer features than each of others
#            faster         better is faster than each of others (paired interleaved timing rounds)
#   better   the variant the paper says is better; others: the variants it is compared with
#   text     the claim in our words (numbers as the paper prints them)
#   where    where in the paper the claim is made
claims:
  - id: 000-canny-lower-rms
    paper: "000"
    kind: rms_lower
    better: canny
    others: [saxena_nb]
    text: "Canny has a lower RMS error than Nevatia-Babu in every environment"
    where: >-
      abstract ("our outputs gave better results as compared to [1]"), section 3.2 ("our output
      less RMS error as compared to [1]"), Table 1 (all four rows), section IV
  - id: 000-feature-counts
    paper: "000"
    kind: feature_counts
    better: canny
    others: [saxena_nb]
    text: "Canny uses 456 features against Nevatia-Babu's 646"
    where: "section 2.2 (24 x 19 = 456 against 34 x 19 = 646), section 3.2, Table 2"
  - id: 000-canny-faster
    paper: "000"
    kind: faster
    better: canny
    others: [saxena_nb]
    text: "Canny is faster than Nevatia-Babu"
    where: "section 3.2 (total computation time 24 s against 44 s), Table 2"
  - id: 001-haze-lowest-rms
    paper: "001"
    kind: rms_lower
    better: haze
    others: [texture_energy, texture_gradient]
    text: "Haze has the lowest RMS error in every environment"
    where: >-
      abstract, section 3.2 ("Haze has the least RMS error ... in all the environments
      tested"), Table 1, section IV
  - id: 001-haze-fastest
    paper: "001"
    kind: faster
    better: haze
    others: [texture_energy, texture_gradient]
    text: "Haze is the fastest cue"
    where: "section 3.2 (9.8 s against 29.4 s and 44.1 s), Table 2, section IV"
  - id: 001-haze-fewest-features
    paper: "001"
    kind: fewer_features
    better: haze
    others: [texture_energy, texture_gradient]
    text: "Haze uses the fewest features"
    where: "section 2.2 (19 x 4 = 76), section 3.2 (76 against 228 and 342), Table 2, section IV"

# Published results on Make3D's later benchmark protocol (train on Train400, test on Test134),
# shown beside the replicated train400_test134 runs. Every number names the file it was read
# from (a public repository and path, at the commit stored by the search index).
#   values / printed  rel (mean relative error), log10 (mean |log10| error), rms_m (RMS, metres)
#   criterion   c1                 ground truth < 70 m, pooled over every test pixel
#               per_image_no_cap   each error computed per image over all its pixels (no depth
#                                  cap), then averaged over the test images
#               unstated           the source does not say
#   confirmed   true: the numbers were read in the source named; false: kept with a note only
#   source      {repo, path, commit, where}: the file the numbers were read from
#   criterion_source  the file the criterion was read from, when it is another one
#   protocol    the protocol of replication/evaluation/protocols.yaml our runs are scored by beside
#               this row (laina_c1: Laina et al.'s script; karsch: Karsch et al.'s script)
#   protocol_assumed  true when the source does not state the row's criterion and `protocol` is
#               the reading of the source that quotes it (an assumption, said so in the report)
# Not added (no stored source found; searched code/pages/docs for Make3D Test134 tables with
# Saxena et al.'s MRF, "Make3D" PAMI 2009, "0.370"/"0.187"): Saxena et al.'s supervised MRF and
# the Make3D MRF itself.
test134:
  - id: t134-liu2015
    method: "Liu et al., CVPR 2015 (DCNF-FCSP)"
    values: {rel: 0.314, log10: 0.119, rms_m: 8.60}
    printed: {rel: "0.314", log10: "0.119", rms_m: "8.60"}
    criterion: unstated
    confirmed: true
    source:
      repo: irolaina/FCRN-DepthPrediction
      path: README.md
      commit: 14b6f42c5488949fbe5dc68e08705df669f9dee5
      where: "Results, table 'State of the art on Make3D' (columns rel, rms, log10)"
    protocol: laina_c1
    protocol_assumed: true
    note: >-
      quoted by Laina et al. beside their own C1 numbers; the README does not name this row's
      criterion, and no source read here confirms that it is C1
  - id: t134-li2015
    method: "Li et al., CVPR 2015"
    values: {rel: 0.278, log10: 0.092, rms_m: 7.19}
    printed: {rel: "0.278", log10: "0.092", rms_m: "7.19"}
    criterion: unstated
    confirmed: true
    source:
      repo: irolaina/FCRN-DepthPrediction
      path: README.md
      commit: 14b6f42c5488949fbe5dc68e08705df669f9dee5
      where: "Results, table 'State of the art on Make3D' (columns rel, rms, log10)"
    protocol: laina_c1
    protocol_assumed: true
    note: >-
      quoted by Laina et al. beside their own C1 numbers; the README does not name this row's
      criterion, and no source read here confirms that it is C1
  - id: t134-laina2016
    method: "Laina et al., 3DV 2016 (FCRN, ResNet-UpProj)"
    values: {rel: 0.175, log10: 0.072, rms_m: 4.45}
    printed: {rel: "0.175", log10: "0.072", rms_m: "4.45"}
    criterion: c1
    confirmed: true
    source:
      repo: irolaina/FCRN-DepthPrediction
      path: README.md
      commit: 14b6f42c5488949fbe5dc68e08705df669f9dee5
      where: "Results, table 'State of the art on Make3D', row 'Ours'"
    criterion_source:
      repo: irolaina/FCRN-DepthPrediction
      path: matlab/evaluateMake3D.m
      commit: 22c87b92f66080ce286b3f04023670278f919db7
      where: >-
        c1_mask = depths > 0 & depths < 70, passed to matlab/error_metrics.m, which averages
        over the masked pixels of the whole test set
    note: >-
      evaluated on 460 x 345 depth maps (the 55 x 305 ground truth resized with nearest
      neighbour), not on the laser grid; the script asserts all 134 Test134 images
    protocol: laina_c1
    protocol_assumed: false
  - id: t134-karsch2014
    method: "Karsch et al., DepthTransfer (ECCV 2012 / TPAMI 2014)"
    values: {rel: 0.3608, log10: 0.1480, rms_m: 15.1446}
    printed: {rel: "0.3608", log10: "0.1480", rms_m: "15.1446"}
    criterion: per_image_no_cap
    confirmed: true
    source:
      repo: kevinkarsch/depth-transfer
      path: depth-transfer/evaluateMake3dDataset.m
      commit: 0351ffcade5e9b90e10cf378325a4051295757a6
      where: "the expected output printed at the end of the script ('Error averaged over all test data')"
    note: >-
      rel, log10 and rmse are computed per image over every pixel of a 460 x 345 map (no
      depth cap, no validity mask), then averaged over the 134 test images; these are the
      script's own expected output (0.361 / 0.148 / 15.1 to three figures)
    protocol: karsch
    protocol_assumed: false

