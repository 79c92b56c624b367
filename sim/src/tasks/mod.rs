//! The task registry. Each task lives in its own file behind [`crate::task::Task`];
//! adding one is a new file plus a line in [`ALL`].

mod close_box;
mod close_drawer;
mod close_laptop_lid;
mod drawer_common;
mod lid_common;
mod open_drawer;
mod push_button;
mod turn_tap;

use crate::task::Task;

pub use close_box::CloseBox;
pub use close_drawer::CloseDrawer;
pub use close_laptop_lid::CloseLaptopLid;
pub use open_drawer::OpenDrawer;
pub use push_button::PushButton;
pub use turn_tap::TurnTap;

/// Every task, in registry order.
pub static ALL: &[&dyn Task] = &[
    &OpenDrawer,
    &CloseDrawer,
    &PushButton,
    &CloseBox,
    &TurnTap,
    &CloseLaptopLid,
];

/// The task called `name`.
pub fn by_name(name: &str) -> Option<&'static dyn Task> {
    ALL.iter().copied().find(|t| t.name() == name)
}

/// Every task's name, for error messages.
pub fn names() -> Vec<&'static str> {
    ALL.iter().map(|t| t.name()).collect()
}
