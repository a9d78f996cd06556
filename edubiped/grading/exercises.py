"""The one table of the course's exercises: what each asks for, where it is taught, what it may not call.

An exercise is a file of ``docs/examples/`` (``<stem>.py``) whose functions a student fills in; its
grader is ``edubiped/grading/graders/grade_<stem>.py``. ``forbidden`` names the package's own
functions that compute the exercise's answer: a student's function that calls one of them, directly
or through a wrapper, scores 0 on that test (docs/examples/README.md, "Using the package's own
functions"). Functions of *other* exercises and helpers (``physics.reference.plux``, ``skew``,
``forward_kinematics`` in the RNEA exercise, ...) may be called.

docs/examples/README.md and docs/README.md list the exercises in this order; tests/test_grade.py
checks that they agree with this table.
"""
from typing import NamedTuple


class Exercise(NamedTuple):
    id: str  # "2.4": chapter 2, exercise 4; the student's NotImplementedError says "Exercise 2.4: ..."
    stem: str  # file name without .py, in docs/examples/ and the student's folder
    title: str
    chapter: str  # docs/<chapter>
    section: str  # the section to reread, as its heading reads
    functions: tuple  # what the student writes
    forbidden: tuple  # dotted names of the package's functions that compute the answer


EXERCISES = (
    Exercise("1.1", "ex1_1_cross_products", "motion and force cross products", "notation.md",
             "Conventions (spatial vectors, RBDA eqs. 2.31-2.32)", ("crm", "crf"),
             ("physics.reference.crm", "physics.reference.crf")),
    Exercise("1.2", "ex1_2_plucker", "a Plücker transform and its force twin", "notation.md",
             "Conventions (Plücker transforms, RBDA eq. 2.24)", ("plux", "force_transform"),
             ("physics.reference.plux", "physics.reference.plux_inverse")),
    Exercise("2.1", "ex2_1_forward_kinematics", "joint transforms and forward kinematics", "physics.md",
             "§2 Forward kinematics", ("jcalc", "forward_kinematics"),
             ("physics.reference.jcalc", "physics.reference.forward_kinematics", "physics.dynamics.body_poses",
              "physics.dynamics.compute_kinematics", "physics.dynamics.forward_kinematics_kernel")),
    Exercise("2.2", "ex2_2_rnea", "inverse dynamics: RNEA", "physics.md", "§3 Inverse dynamics — RNEA",
             ("rnea",), ("physics.reference.rnea", "physics.dynamics.rnea", "physics.dynamics.rnea_kernel")),
    Exercise("2.3", "ex2_3_crba", "the joint-space inertia matrix: CRBA", "physics.md",
             "§4 Joint-space inertia — CRBA", ("crba",), ("physics.reference.crba", "physics.dynamics.crba",
                                                         "physics.dynamics.crba_kernel")),
    Exercise("2.4", "ex2_4_aba", "forward dynamics: ABA", "physics.md", "§5 Forward dynamics — ABA",
             ("aba",), ("physics.reference.aba", "physics.dynamics.aba", "physics.dynamics.aba_kernel",
                        "physics.reference.crba", "physics.dynamics.crba", "physics.dynamics.crba_kernel")),
    Exercise("2.5", "ex2_5_stable_pd", "a stable-PD drive", "physics.md",
             "§8 Stable PD drives, damping and the body servo", ("stable_pd_torque",),
             ("physics.reference.stable_pd_torque",)),
    Exercise("2.6", "ex2_6_contact_impulse", "one contact impulse with Coulomb friction", "physics.md",
             "§9 Contacts and joint limits", ("contact_impulse",),
             ("physics.reference.contact_impulse", "physics.reference.pgs_sweep")),
    Exercise("3.1", "ex3_1_leg_kinematics", "where is the foot: forward kinematics of a leg", "biped.md",
             "Frames and conventions; Bodies, joints and drives", ("foot_pose",),
             ("physics.reference.forward_kinematics", "physics.dynamics.body_poses",
              "physics.dynamics.compute_kinematics", "physics.dynamics.shape_poses",
              "physics.dynamics.forward_kinematics_kernel")),
    Exercise("4.1", "ex4_1_reward_terms", "reward terms: the height and limb penalties", "environment.md",
             "Reward", ("height", "limb"), ("edubiped.envs.rewards.compute", "edubiped.envs.rewards.evaluate_terms")),
    Exercise("5.1", "ex5_1_gae", "generalised advantage estimation", "ppo.md",
             "The algorithm (step 2, GAE)", ("compute_gae",), ("edubiped.rl.ppo.compute_gae",)),
    Exercise("5.2", "ex5_2_ppo_loss", "the PPO clipped losses", "ppo.md", "The algorithm (step 3, Update)",
             ("clipped_surrogate_loss", "clipped_value_loss"), ("edubiped.rl.ppo.ppo_losses",)),
    Exercise("6.1", "ex6_1_explained_variance", "explained variance: is the critic learning?", "training.md",
             "Healthy numbers", ("explained_variance",), ("edubiped.rl.ppo.explained_variance",)),
    Exercise("7.1", "ex7_1_milestone_rule", "the curriculum's milestone rule", "curriculum.md",
             "Lessons and milestones", ("assistance_scale", "progress", "MilestoneAgent"),
             ("curriculum.lessons.Curriculum.scale", "curriculum.lessons.Curriculum.progress",
              "curriculum.controllers.AgentCurriculumController.episode_ended")),
)

BY_ID = {exercise.id: exercise for exercise in EXERCISES}
BY_STEM = {exercise.stem: exercise for exercise in EXERCISES}


def find(name):
    """The exercise named by its id ("2.4"), its file stem ("ex2_4_aba", with or without .py) or the
    stem's last part ("aba"); raises KeyError with one line listing the valid names."""
    name = name.removesuffix(".py")
    if name in BY_ID:
        return BY_ID[name]
    if name in BY_STEM:
        return BY_STEM[name]
    matches = [e for e in EXERCISES if e.stem.split("_", 2)[-1] == name]
    if len(matches) == 1:
        return matches[0]
    raise KeyError(f"unknown exercise {name!r}; valid: {', '.join(e.id for e in EXERCISES)} "
                   f"or a file name such as {EXERCISES[3].stem}")


def reread(exercise):
    """'docs/physics.md, §5 Forward dynamics — ABA': where a student goes back to."""
    return f"docs/{exercise.chapter}, {exercise.section}"
