/* The names of the external functions of linalg.c and model.c, prefixed when
 * FMI2_FUNCTION_PREFIX is defined.
 *
 * A tool that imports source FMUs may compile several into one program, each with
 * FMI2_FUNCTION_PREFIX set to its model identifier (FMI 2.0, section 2.1.1: then
 * fmi2Functions.h names the fmi2 functions QuadrotorPlant_fmi2DoStep and so on).
 * The two quad-fmu FMUs share these sources, so their own external functions are
 * prefixed the same way; a test links both FMUs' sources into one program with
 * their prefixes, which fails on any external name missing here. Without the
 * macro (the binaries of the FMUs) every name is as written. */
#ifndef QF_PREFIX_H
#define QF_PREFIX_H

#ifdef FMI2_FUNCTION_PREFIX
#define QF_PASTE_(a, b) a##b
#define QF_PASTE(a, b) QF_PASTE_(a, b)
#define QF_PREFIXED(name) QF_PASTE(FMI2_FUNCTION_PREFIX, name)
#define qf_additions_check           QF_PREFIXED(qf_additions_check)
#define qf_additions_defaults        QF_PREFIXED(qf_additions_defaults)
#define qf_additions_on              QF_PREFIXED(qf_additions_on)
#define qf_bl1                       QF_PREFIXED(qf_bl1)
#define qf_bl2                       QF_PREFIXED(qf_bl2)
#define qf_care_residual             QF_PREFIXED(qf_care_residual)
#define qf_care_scratch              QF_PREFIXED(qf_care_scratch)
#define qf_check_step_size           QF_PREFIXED(qf_check_step_size)
#define qf_cholesky_ok               QF_PREFIXED(qf_cholesky_ok)
#define qf_closed_loop_transition    QF_PREFIXED(qf_closed_loop_transition)
#define qf_cond1                     QF_PREFIXED(qf_cond1)
#define qf_controller_held           QF_PREFIXED(qf_controller_held)
#define qf_controller_init           QF_PREFIXED(qf_controller_init)
#define qf_controller_init_full      QF_PREFIXED(qf_controller_init_full)
#define qf_controller_reset          QF_PREFIXED(qf_controller_reset)
#define qf_controller_set_tau_motor  QF_PREFIXED(qf_controller_set_tau_motor)
#define qf_controller_step           QF_PREFIXED(qf_controller_step)
#define qf_controller_step_rates     QF_PREFIXED(qf_controller_step_rates)
#define qf_desaturate                QF_PREFIXED(qf_desaturate)
#define qf_f                         QF_PREFIXED(qf_f)
#define qf_hover_speed               QF_PREFIXED(qf_hover_speed)
#define qf_inverse                   QF_PREFIXED(qf_inverse)
#define qf_largest_entries           QF_PREFIXED(qf_largest_entries)
#define qf_largest_fraction          QF_PREFIXED(qf_largest_fraction)
#define qf_lu                        QF_PREFIXED(qf_lu)
#define qf_lu_solve                  QF_PREFIXED(qf_lu_solve)
#define qf_lyapunov                  QF_PREFIXED(qf_lyapunov)
#define qf_mat4_vec                  QF_PREFIXED(qf_mat4_vec)
#define qf_norm1                     QF_PREFIXED(qf_norm1)
#define qf_parameters_check          QF_PREFIXED(qf_parameters_check)
#define qf_plant_advance             QF_PREFIXED(qf_plant_advance)
#define qf_plant_init                QF_PREFIXED(qf_plant_init)
#define qf_plant_reset               QF_PREFIXED(qf_plant_reset)
#define qf_plant_set_input           QF_PREFIXED(qf_plant_set_input)
#define qf_real_schur                QF_PREFIXED(qf_real_schur)
#define qf_riccati_init              QF_PREFIXED(qf_riccati_init)
#define qf_riccati_reset             QF_PREFIXED(qf_riccati_reset)
#define qf_riccati_solve             QF_PREFIXED(qf_riccati_solve)
#define qf_rotor_maps                QF_PREFIXED(qf_rotor_maps)
#define qf_rotor_speeds              QF_PREFIXED(qf_rotor_speeds)
#define qf_sdc                       QF_PREFIXED(qf_sdc)
#define qf_tuned_weights             QF_PREFIXED(qf_tuned_weights)
#define qf_vehicle_check             QF_PREFIXED(qf_vehicle_check)
#endif

#endif
