//! Pictures of one robot's situation, for the people who supervise it (`fleet serve`'s seat
//! page), and the keys they teleoperate with.
//!
//! An environment draws a robot as one or more [`View`]s — a top view of a table, a side view of
//! a cart and pole — each a rectangle of the world with a few [`Shape`]s in world coordinates.
//! Shapes carry a [`Role`] rather than a colour, so every environment's pictures read alike: the
//! robot's body, its goal, constraint regions, obstacles. The page scales a view to its canvas.
//!
//! ```
//! use fleet_framework::drawing::{Drawing, Role, View};
//!
//! let top = View::new("top", [-0.5, 0.5], [-0.5, 0.5])
//!     .rect([0.0, 0.0], [1.0, 1.0], 0.0, Role::Surface)
//!     .circle([0.2, 0.1], 0.05, Role::Goal)
//!     .rect([-0.1, 0.0], [0.05, 0.05], 0.3, Role::Body);
//! let drawing = Drawing::from(top);
//! assert_eq!(drawing.views[0].shapes.len(), 3);
//! ```

use serde::Serialize;

/// What a shape stands for; the page chooses its colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The ground, table or plate the task happens on.
    Surface,
    /// A region where c(s) = 1.
    Constraint,
    /// Something to go around (in the constraint set or not).
    Obstacle,
    /// The goal.
    Goal,
    /// The robot or the object it moves.
    Body,
    /// A tool or link of the robot (a pusher, an arm's links, a pole).
    Tool,
    /// A path or trace (planned or past).
    Path,
}

/// One shape of a view, in world coordinates (x to the right, y up).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    /// A filled disc.
    Circle {
        /// Its centre.
        center: [f32; 2],
        /// Its radius.
        radius: f32,
        /// What it is.
        role: Role,
    },
    /// A filled rectangle, rotated by `angle` (radians, counter-clockwise) about its centre.
    Rect {
        /// Its centre.
        center: [f32; 2],
        /// Its width and height.
        size: [f32; 2],
        /// Its rotation.
        angle: f32,
        /// What it is.
        role: Role,
    },
    /// A polyline, `width` world units wide.
    Line {
        /// Its points.
        points: Vec<[f32; 2]>,
        /// Its width.
        width: f32,
        /// What it is.
        role: Role,
    },
    /// A ring (an unfilled circle), e.g. a tolerance around a goal.
    Ring {
        /// Its centre.
        center: [f32; 2],
        /// Its radius.
        radius: f32,
        /// What it is.
        role: Role,
    },
}

/// One view of the world: the rectangle `x` × `y` and the shapes in it, painted in order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct View {
    /// Its caption ("top", "side", "map").
    pub title: String,
    /// The horizontal extent shown, left to right.
    pub x: [f32; 2],
    /// The vertical extent shown, bottom to top.
    pub y: [f32; 2],
    /// The shapes, back to front.
    pub shapes: Vec<Shape>,
}

impl View {
    /// An empty view of the rectangle `x` × `y`.
    #[must_use]
    pub fn new(title: &str, x: [f32; 2], y: [f32; 2]) -> Self {
        Self { title: title.to_owned(), x, y, shapes: Vec::new() }
    }

    /// Adds a disc.
    #[must_use]
    pub fn circle(mut self, center: [f32; 2], radius: f32, role: Role) -> Self {
        self.shapes.push(Shape::Circle { center, radius, role });
        self
    }

    /// Adds a ring.
    #[must_use]
    pub fn ring(mut self, center: [f32; 2], radius: f32, role: Role) -> Self {
        self.shapes.push(Shape::Ring { center, radius, role });
        self
    }

    /// Adds a rectangle of `size` centred at `center`, rotated by `angle` radians.
    #[must_use]
    pub fn rect(mut self, center: [f32; 2], size: [f32; 2], angle: f32, role: Role) -> Self {
        self.shapes.push(Shape::Rect { center, size, angle, role });
        self
    }

    /// Adds a polyline.
    #[must_use]
    pub fn line(mut self, points: Vec<[f32; 2]>, width: f32, role: Role) -> Self {
        self.shapes.push(Shape::Line { points, width, role });
        self
    }
}

/// A robot's situation as its environment draws it: one or more views.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Drawing {
    /// The views, shown side by side.
    pub views: Vec<View>,
}

impl From<View> for Drawing {
    fn from(view: View) -> Self {
        Self { views: vec![view] }
    }
}

impl Drawing {
    /// Adds a view.
    #[must_use]
    pub fn with(mut self, view: View) -> Self {
        self.views.push(view);
        self
    }
}

/// A key a person teleoperates with, and the action it sends.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionKey {
    /// The key, as a browser names it (`KeyboardEvent.key`: "ArrowUp", "a", "1").
    pub key: String,
    /// What it does, for the page's legend ("push +x").
    pub label: String,
    /// The action, in the environment's action space.
    pub action: Vec<f32>,
}

impl ActionKey {
    /// Key `key` sends `action`, described as `label`.
    pub fn new(key: &str, label: &str, action: Vec<f32>) -> Self {
        Self { key: key.to_owned(), label: label.to_owned(), action }
    }
}
