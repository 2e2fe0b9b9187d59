//! The paper's reported numbers (L-SA, ICML 2023: Tables 1–4), for `actor summary` to print
//! beside ours. Success rates are in %, mean ± std over the paper's seeds; "updates" is the
//! number of learner updates a method needed to reach the table's baseline's best rate; SEI is
//! printed as the paper prints it, `100 · n_baseline / n_method` (above 100 = fewer updates than
//! the baseline).

/// One row of a table: the method as this project names it and the paper's (SR mean, SR std, updates, SEI %), `None` where the paper has "-".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The paper's name of the method.
    pub label: &'static str,
    /// This project's method name.
    pub method: &'static str,
    /// Success rate, mean and std, in %.
    pub success: (f64, f64),
    /// Updates to reach the baseline's best.
    pub updates: Option<f64>,
    /// SEI against the baseline, in % (the paper's convention).
    pub sei_percent: Option<f64>,
}

/// One map's block of a table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// The map, as this project names it.
    pub map: &'static str,
    /// The rows, baseline included.
    pub rows: &'static [Row],
}

/// A table of the paper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// "Table 1" etc.
    pub number: u32,
    /// Its caption, shortened.
    pub caption: &'static str,
    /// The method SEI is measured against (`None` in the ablation table, which has no SEI).
    pub baseline: Option<&'static str>,
    /// Its maps.
    pub blocks: &'static [Block],
}

const fn row(
    label: &'static str,
    method: &'static str,
    success: (f64, f64),
    updates: Option<f64>,
    sei_percent: Option<f64>,
) -> Row {
    Row {
        label,
        method,
        success,
        updates,
        sei_percent,
    }
}

const M: f64 = 1e6;

/// Tables 1–4 of the paper, in its order.
pub const TABLES: &[Table] = &[
    Table {
        number: 1,
        caption: "success rate (SR) and SEI compared to GDAN in Studio-6N",
        baseline: Some("gdan"),
        blocks: &[Block {
            map: "studio-6n",
            rows: &[
                row("A3C", "a3c", (1.2, 0.9), None, None),
                row("+ NGU", "ngu", (1.6, 0.0), None, None),
                row("+ GDAN", "gdan", (37.6, 24.1), Some(1.94 * M), Some(100.0)),
                row("+ A5C", "a5c", (48.5, 28.3), Some(1.44 * M), Some(134.72)),
                row("+ L-SA", "lsa", (74.5, 2.7), Some(0.67 * M), Some(289.55)),
            ],
        }],
    },
    Table {
        number: 2,
        caption: "SR of the ablations of sampling and querying in Studio-2N2H",
        baseline: None,
        blocks: &[Block {
            map: "studio-2n2h",
            rows: &[
                row("A3C + SupCon (GDAN)", "gdan", (44.0, 1.3), None, None),
                row(
                    "+ uniform sampling",
                    "uniform-sampling",
                    (49.6, 7.1),
                    None,
                    None,
                ),
                row("+ A5C sampling", "a5c-sampling", (56.4, 17.6), None, None),
                row(
                    "+ adaptive sampling",
                    "adaptive-sampling",
                    (69.7, 21.0),
                    None,
                    None,
                ),
                row("+ A5C querying", "a5c-querying", (57.6, 14.9), None, None),
                row(
                    "+ active querying",
                    "active-querying",
                    (65.9, 11.6),
                    None,
                    None,
                ),
                row("L-SA", "lsa", (86.6, 1.5), None, None),
            ],
        }],
    },
    Table {
        number: 3,
        caption: "Studio-2N2H and Maze-2N2H, SEI compared to A3C",
        baseline: Some("a3c"),
        blocks: &[
            Block {
                map: "studio-2n2h",
                rows: &[
                    row("A3C", "a3c", (45.0, 1.8), Some(1.96 * M), Some(100.0)),
                    row("+ NGU", "ngu", (45.0, 2.2), Some(1.72 * M), Some(113.95)),
                    row("+ GDAN", "gdan", (47.1, 2.6), Some(1.67 * M), Some(117.37)),
                    row("+ A5C", "a5c", (85.4, 1.8), Some(0.88 * M), Some(222.73)),
                    row("+ L-SA", "lsa", (86.6, 1.5), Some(0.4 * M), Some(490.0)),
                ],
            },
            Block {
                map: "maze-2n2h",
                rows: &[
                    row("A3C", "a3c", (32.5, 3.5), Some(1.99 * M), Some(100.0)),
                    row("+ NGU", "ngu", (28.6, 2.2), Some(1.97 * M), None),
                    row("+ GDAN", "gdan", (48.9, 9.5), Some(1.31 * M), Some(151.91)),
                    row("+ A5C", "a5c", (61.0, 1.8), Some(0.61 * M), Some(326.23)),
                    row("+ L-SA", "lsa", (62.3, 12.4), Some(0.40 * M), Some(497.50)),
                ],
            },
        ],
    },
    Table {
        number: 4,
        caption: "Studio-3N3H and Studio-8N, SEI compared to GDAN",
        baseline: Some("gdan"),
        blocks: &[
            Block {
                map: "studio-3n3h",
                rows: &[
                    row("A3C", "a3c", (1.1, 1.3), None, None),
                    row("+ NGU", "ngu", (0.3, 2.2), None, None),
                    row("+ GDAN", "gdan", (57.7, 1.5), Some(2.0 * M), Some(100.0)),
                    row("+ A5C", "a5c", (67.5, 7.3), Some(1.56 * M), Some(128.21)),
                    row("+ L-SA", "lsa", (76.8, 4.1), Some(0.67 * M), Some(298.51)),
                ],
            },
            Block {
                map: "studio-8n",
                rows: &[
                    row("A3C", "a3c", (0.9, 0.3), None, None),
                    row("+ NGU", "ngu", (0.1, 0.1), None, None),
                    row("+ GDAN", "gdan", (12.4, 2.4), Some(1.99 * M), Some(100.0)),
                    row("+ A5C", "a5c", (9.2, 13.9), None, None),
                    row("+ L-SA", "lsa", (19.4, 3.2), Some(0.54 * M), Some(368.52)),
                ],
            },
        ],
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's SEI column is 100 · n_baseline / n_method wherever both counts are given:
    /// e.g. Table 3, L-SA: 1.96 M / 0.4 M = 490 %; Table 1, A5C: 1.94 / 1.44 = 134.72 %.
    /// (Maze-2N2H's NGU row gives no SEI; its 1.99 / 1.97 would be 101 %.)
    #[test]
    fn the_sei_column_is_the_ratio_of_the_update_columns() {
        for table in TABLES.iter().filter(|t| t.baseline.is_some()) {
            for block in table.blocks {
                let base = block
                    .rows
                    .iter()
                    .find(|r| Some(r.method) == table.baseline)
                    .and_then(|r| r.updates)
                    .unwrap();
                for r in block.rows {
                    if let (Some(n), Some(sei)) = (r.updates, r.sei_percent) {
                        let ratio = 100.0 * base / n;
                        assert!(
                            (ratio - sei).abs() / sei < 0.005,
                            "table {} {} {}: {ratio} vs {sei}",
                            table.number,
                            block.map,
                            r.label
                        );
                    }
                }
            }
        }
    }

    /// Every method a table names is one this project runs, and every map one it has.
    #[test]
    fn the_tables_name_known_methods_and_maps() {
        for table in TABLES {
            for block in table.blocks {
                assert!(block.map.parse::<proto::MapName>().is_ok(), "{}", block.map);
                for r in block.rows {
                    assert!(
                        proto::methods::check_method(r.method).is_ok(),
                        "{}",
                        r.method
                    );
                }
            }
        }
    }
}
