//! The task registry. Each task lives in its own file behind [`crate::task::Task`];
//! adding one is a new file plus a line in [`ALL`].

mod close_box;
mod close_door;
mod close_drawer;
mod close_laptop_lid;
mod close_microwave;
mod door_common;
mod drawer_common;
mod lamp_on;
mod lid_common;
mod open_door;
mod open_drawer;
mod open_grill;
mod open_wine_bottle;
mod push_button;
mod slide_cabinet_open;
mod take_item_out_of_drawer;
mod take_umbrella_out_of_umbrella_stand;
mod turn_tap;

use crate::task::Task;

pub use close_box::CloseBox;
pub use close_door::CloseDoor;
pub use close_drawer::CloseDrawer;
pub use close_laptop_lid::CloseLaptopLid;
pub use close_microwave::CloseMicrowave;
pub use lamp_on::LampOn;
pub use open_door::OpenDoor;
pub use open_drawer::OpenDrawer;
pub use open_grill::OpenGrill;
pub use open_wine_bottle::OpenWineBottle;
pub use push_button::PushButton;
pub use slide_cabinet_open::SlideCabinetOpen;
pub use take_item_out_of_drawer::TakeItemOutOfDrawer;
pub use take_umbrella_out_of_umbrella_stand::TakeUmbrellaOutOfUmbrellaStand;
pub use turn_tap::TurnTap;

/// Every task, in registry order.
pub static ALL: &[&dyn Task] = &[
    // The 8 train tasks...
    &CloseBox,
    &CloseDoor,
    &OpenDrawer,
    &PushButton,
    &SlideCabinetOpen,
    &TurnTap,
    &TakeUmbrellaOutOfUmbrellaStand,
    &OpenWineBottle,
    // ...and the 7 novel ones.
    &CloseDrawer,
    &CloseLaptopLid,
    &CloseMicrowave,
    &LampOn,
    &OpenDoor,
    &OpenGrill,
    &TakeItemOutOfDrawer,
];

/// The task called `name`.
pub fn by_name(name: &str) -> Option<&'static dyn Task> {
    ALL.iter().copied().find(|t| t.name() == name)
}

/// Every task's name, for error messages.
pub fn names() -> Vec<&'static str> {
    ALL.iter().map(|t| t.name()).collect()
}
