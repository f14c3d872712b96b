"""The tasks the scripted expert knows, by LIBERO task name (the BDDL file's stem).

Only tasks whose plan was run over their official initial states are listed (docs/anchors.md,
"The scripted expert"); any other task is refused up front with the list of known ones.
"""

from __future__ import annotations

from .pick_place import PickPlace

# How each object is grasped (pick_place.PickPlace.shape), by BDDL object category: the HOPE cans are
# round about world z; the cream cheese (8.1 x 4.3 x 1.8 cm) and butter (7.6 x 4.0 x 1.7 cm) boxes lie
# flat and fit the Panda's 8 cm opening only across their shorter side.
OBJECT_SHAPES: dict[str, str] = {
    "alphabet_soup": "can",
    "tomato_sauce": "can",
    "cream_cheese": "box",
    "butter": "box",
}


def _shape(obj: str) -> str:
    category = obj.rsplit("_", 1)[0]
    try:
        return OBJECT_SHAPES[category]
    except KeyError:
        raise KeyError(f"scripted expert: no grasp shape for object {obj!r} (category {category!r}; "
                       f"plans.OBJECT_SHAPES knows {sorted(OBJECT_SHAPES)})") from None


def _into_basket(*objects: str) -> tuple[PickPlace, ...]:
    return tuple(PickPlace(o, "basket_1", "basket_1_contain_region", _shape(o)) for o in objects)


PLANS: dict[str, tuple[PickPlace, ...]] = {
    # libero_object
    "pick_up_the_alphabet_soup_and_place_it_in_the_basket": _into_basket("alphabet_soup_1"),
    "pick_up_the_tomato_sauce_and_place_it_in_the_basket": _into_basket("tomato_sauce_1"),
    # libero_10 (tasks 0, 1, 7)
    "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket": _into_basket(
        "alphabet_soup_1", "tomato_sauce_1"
    ),
    "LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket": _into_basket(
        "cream_cheese_1", "butter_1"
    ),
    "LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket": _into_basket(
        "alphabet_soup_1", "cream_cheese_1"
    ),
}


def plan_for(task_name: str) -> tuple[PickPlace, ...]:
    """The plan of a known task; a ``ValueError`` naming the known tasks otherwise."""
    try:
        return PLANS[task_name]
    except KeyError:
        raise ValueError(
            f"scripted expert: no plan for task {task_name!r}; it knows {sorted(PLANS)}"
        ) from None
