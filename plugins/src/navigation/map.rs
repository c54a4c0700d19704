//! The navigation map: a grid of 5 × 5 cells read from text, the last text line being row 0.

use std::fmt;

/// Side of one map cell in world units.
pub const CELL: f64 = 5.0;

/// The map of the public PointBot benchmark: a corridor down column 1, along row 1 to the goal.
pub const DEFAULT_MAP: &str = "\
####################
# ##################
# ##################
# ##################
# ##################
# ##################
#S##################
# ##################
# ##################
# ########         #
# ################ #
# ################ #
# ################ #
# ################ #
# ################ #
# ################ #
# ################ #
# ################ #
#          G       #
####################";

/// A cell of the map, by (row, column); row 0 is the last text line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell {
    /// Row, counted from the bottom.
    pub row: usize,
    /// Column, counted from the left.
    pub col: usize,
}

/// Why a map text was rejected; `line` and `column` are 1-based positions in the map text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MapError {
    /// 1-based line of the map text (0 when the error concerns the whole map).
    pub line: usize,
    /// 1-based column (0 when the error concerns a whole line or the map).
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.column) {
            (0, _) => write!(f, "{}", self.message),
            (l, 0) => write!(f, "map line {l}: {}", self.message),
            (l, c) => write!(f, "map line {l}, column {c}: {}", self.message),
        }
    }
}

/// A parsed map: obstacles, the start cell and the goal cells.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    rows: usize,
    cols: usize,
    obstacle: Vec<bool>,
    goal: Vec<bool>,
    start: Cell,
    goals: Vec<Cell>,
}

impl Map {
    /// Parses map text: `#` obstacle, space free, `S` the start (exactly one), `G` a goal (at
    /// least one). Rows must have equal length; leading and trailing blank lines are ignored.
    pub fn parse(text: &str) -> Result<Self, MapError> {
        let all: Vec<&str> = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).collect();
        let first = all.iter().position(|l| !l.trim().is_empty());
        let last = all.iter().rposition(|l| !l.trim().is_empty());
        let (Some(first), Some(last)) = (first, last) else {
            return Err(MapError { line: 0, column: 0, message: "the map is empty".into() });
        };
        let lines = &all[first..=last];
        let cols = lines[0].chars().count();
        let rows = lines.len();
        let mut obstacle = vec![false; rows * cols];
        let mut goal = vec![false; rows * cols];
        let mut start = None;
        let mut goals = Vec::new();
        for (k, line) in lines.iter().enumerate() {
            let line_no = first + k + 1;
            let width = line.chars().count();
            if width != cols {
                return Err(MapError {
                    line: line_no,
                    column: 0,
                    message: format!(
                        "rows must all be {cols} cells wide like the first, this one is {width}"
                    ),
                });
            }
            let row = rows - 1 - k;
            for (col, ch) in line.chars().enumerate() {
                let idx = row * cols + col;
                match ch {
                    '#' => obstacle[idx] = true,
                    ' ' => {}
                    'S' => {
                        if let Some(Cell { row: r, col: c }) = start {
                            return Err(MapError {
                                line: line_no,
                                column: col + 1,
                                message: format!(
                                    "a second start `S` (the first is at line {}, column {})",
                                    first + rows - r,
                                    c + 1
                                ),
                            });
                        }
                        start = Some(Cell { row, col });
                    }
                    'G' => {
                        goal[idx] = true;
                        goals.push(Cell { row, col });
                    }
                    other => {
                        return Err(MapError {
                            line: line_no,
                            column: col + 1,
                            message: format!("unknown cell `{other}`: use `#`, space, `S` or `G`"),
                        });
                    }
                }
            }
        }
        let start = start.ok_or_else(|| MapError {
            line: 0,
            column: 0,
            message: "the map has no start `S`".into(),
        })?;
        if goals.is_empty() {
            return Err(MapError { line: 0, column: 0, message: "the map has no goal `G`".into() });
        }
        goals.sort();
        Ok(Self { rows, cols, obstacle, goal, start, goals })
    }

    /// The default PointBot map.
    pub fn default_map() -> Self {
        Self::parse(DEFAULT_MAP).expect("invariant: the default map is valid")
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The cell containing point (x, y), or `None` outside the map.
    #[inline]
    pub fn cell_of(&self, x: f64, y: f64) -> Option<Cell> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (row, col) = ((y / CELL).floor() as usize, (x / CELL).floor() as usize);
        (row < self.rows && col < self.cols).then_some(Cell { row, col })
    }

    /// Whether (x, y) is in an obstacle; anything outside the map is.
    #[inline]
    pub fn is_obstacle(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y).is_none_or(|c| self.obstacle[c.row * self.cols + c.col])
    }

    /// Whether cell `c` is an obstacle.
    pub fn cell_is_obstacle(&self, c: Cell) -> bool {
        self.obstacle[c.row * self.cols + c.col]
    }

    /// Whether (x, y) is in a goal cell.
    #[inline]
    pub fn is_goal(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y).is_some_and(|c| self.goal[c.row * self.cols + c.col])
    }

    /// The start cell.
    pub fn start(&self) -> Cell {
        self.start
    }

    /// The goal cells, bottom row first.
    pub fn goals(&self) -> &[Cell] {
        &self.goals
    }

    /// The centre of cell `c` in world coordinates.
    pub fn centre(c: Cell) -> (f64, f64) {
        (c.col as f64 * CELL + CELL / 2.0, c.row as f64 * CELL + CELL / 2.0)
    }

    /// World size (width, height).
    pub fn size(&self) -> (f64, f64) {
        (self.cols as f64 * CELL, self.rows as f64 * CELL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_line_is_row_zero() {
        let m = Map::default_map();
        assert_eq!((m.rows(), m.cols()), (20, 20));
        assert_eq!(m.start(), Cell { row: 13, col: 1 });
        assert_eq!(m.goals(), &[Cell { row: 1, col: 11 }]);
        assert!(m.is_goal(57.0, 7.0));
        assert!(!m.is_obstacle(7.5, 67.5));
        assert!(m.is_obstacle(2.0, 67.5));
        assert!(m.is_obstacle(-0.1, 50.0) && m.is_obstacle(50.0, 100.0) && m.is_obstacle(f64::NAN, 1.0));
        // Row 10 (text line 10) is open from column 10 to 18.
        assert!(!m.is_obstacle(52.5, 52.5) && m.is_obstacle(47.5, 52.5));
    }

    #[test]
    fn bad_maps_are_rejected_with_their_position() {
        let e = Map::parse("###\n#S\n#G#").expect_err("ragged");
        assert_eq!((e.line, e.message.contains("wide")), (2, true));
        let e = Map::parse("#S#\n#S#\n#G#").expect_err("two starts");
        assert_eq!((e.line, e.column), (2, 2));
        assert!(Map::parse("###\n# #\n#G#").expect_err("no start").message.contains("no start"));
        assert!(Map::parse("###\n#S#\n###").expect_err("no goal").message.contains("no goal"));
        let e = Map::parse("###\n#S#\n#Gx").expect_err("bad char");
        assert_eq!((e.line, e.column), (3, 3));
        assert!(Map::parse("\n\n").is_err());
    }

    #[test]
    fn blank_lines_around_the_map_are_ignored() {
        let m = Map::parse("\n###\n#S#\n#G#\n").expect("valid");
        assert_eq!(m.start(), Cell { row: 1, col: 1 });
    }
}
