"""Published results of the thesis, for side-by-side comparison only (never used by a model).

Table 3.4 (IAE, ISCE, IADE, IADCE of the single-cylinder rig, a = 20 mm, 3 cycles),
as printed, columns CFFPI, OSFFPI, PI (the ARHNNSMC-AB and ASMIC columns are
outside baselines whose laws the thesis does not give); Table 4.1 of the serial leg (spec manipulators
5.1) with its OCR doubts (spec 7 M1).
"""
from __future__ import annotations

TABLE_3_4_FREQS = (0.1, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0)

# index -> controller -> values at TABLE_3_4_FREQS
TABLE_3_4 = {
    'IAE': {
        'cffpi': (0.126, 0.110, 0.210, 0.135, 0.220, 0.468, 0.965, 1.840),
        'osffpi': (0.124, 0.086, 0.182, 0.107, 0.212, 0.267, 0.884, 1.835),
        'pi': (0.253, 0.214, 0.482, 0.253, 0.714, 0.810, 1.050, 1.856),
    },
    'ISCE': {
        'cffpi': (0.0074, 0.0184, 0.0310, 0.1045, 0.3821, 0.4123, 0.7517, 0.8450),
        'osffpi': (0.0045, 0.0148, 0.0246, 0.0795, 0.1546, 0.2662, 0.6213, 1.2463),
        'pi': (0.0064, 0.0014, 0.0187, 0.0025, 0.0353, 0.0543, 0.0733, 0.1672),
    },
    'IADE': {
        'cffpi': (25.89, 11.26, 8.75, 9.73, 10.12, 12.57, 15.70, 18.38),
        'osffpi': (12.89, 3.813, 8.63, 8.75, 9.49, 11.36, 13.56, 17.73),
        'pi': (4.17, 12.41, 8.02, 5.84, 13.57, 15.68, 17.23, 20.02),
    },
    'IADCE': {
        'cffpi': (15.42, 4.56, 3.12, 4.45, 6.54, 10.35, 13.12, 12.38),
        'osffpi': (2.94, 1.95, 2.61, 3.75, 5.79, 7.86, 11.20, 12.60),
        'pi': (17.88, 4.53, 2.91, 3.78, 4.78, 5.21, 5.88, 6.45),
    },
}

# Fig. 3.17 / sec. 3.10 (read from the text): FD pump power and approximate VD savings.
FD_POWER_W = 10.6e3
POWER_SAVED_1HZ_W = 9.0e3   # "about 9 kW at 1 Hz"
POWER_SAVED_9HZ_W = 6.0e3   # "about 6 kW at 9 Hz"


# --- Serial leg: thesis Table 4.1 (spec manipulators 5.1, rebuilt from the OCR; 7 MPa, n = 2 cycles,
# a = 35 mm vertical / 40 mm circle). Values as printed, in the thesis' units (TABLE_4_1_UNITS).

#: the eight conditions of Table 4.1, in its column order: (plan, frequency [Hz])
TABLE_4_1_CONDITIONS = tuple((plan, f) for plan in ('vertical', 'circle') for f in (0.1, 0.2, 0.5, 1.0))

#: index -> (factor from the SI value of ``run_data.evaluate`` to the printed number, printed unit)
TABLE_4_1_UNITS = {
    'IAE_f': (1.0, ''), 'RMSE_f': (1e3, 'mm'),
    'IAE_l': (1e3, 'x10^3'), 'RMSE_l': (1e3, 'mm'),
    'IAE_u': (1e3, 'x10^3'), 'RMSE_u': (1e3, 'mm'),
    'CE_l': (1e3, 'x10^3'), 'CE_u': (1e3, 'x10^3'),
    'TV_l': (1.0, 'V s'), 'TV_u': (1.0, 'V s'),
}

# index -> controller -> values at TABLE_4_1_CONDITIONS (printed units)
TABLE_4_1 = {
    'IAE_f': {'osffpid': (0.59, 0.62, 0.67, 0.72, 0.60, 0.61, 0.61, 0.64),
              'pid': (0.92, 1.15, 2.00, 2.26, 1.11, 1.33, 1.89, 2.17)},
    'RMSE_f': {'osffpid': (24.12, 24.52, 24.34, 26.74, 24.65, 24.71, 24.74, 25.25),
               'pid': (32.10, 38.45, 80.31, 82.32, 40.99, 42.32, 84.41, 90.11)},
    'IAE_l': {'osffpid': (5.88, 12.56, 25.59, 70.8, 8.32, 9.68, 27.6, 6.315),
              'pid': (25.49, 44.07, 81.18, 134.2, 20.99, 36.28, 81.64, 134.5)},
    'RMSE_l': {'osffpid': (0.26, 0.49, 0.98, 1.74, 0.38, 0.43, 1.23, 1.29),
               'pid': (1.11, 1.73, 3.16, 5.22, 0.90, 1.63, 3.64, 5.98)},
    'IAE_u': {'osffpid': (5.83, 4.64, 12.86, 33.24, 1.44, 1.5, 18.21, 6.23),
              'pid': (13.96, 20.73, 33.96, 53.49, 9.16, 15.31, 32.93, 56.4)},
    'RMSE_u': {'osffpid': (0.23, 0.17, 0.50, 1.29, 0.07, 0.08, 0.82, 0.29),
               'pid': (0.55, 0.82, 1.32, 2.09, 0.41, 0.68, 1.46, 2.51)},
    'CE_l': {'osffpid': (5.2, 5.2, 4.2, 5.1, 4.88, 5.1, 4.1, 4.98),
             'pid': (4.96, 5.43, 5.3, 5.8, 4.6, 4.2, 4.3, 4.5)},
    'CE_u': {'osffpid': (8.6, 8.14, 4.82, 4.52, 7.14, 6.64, 6.92, 7.1),
             'pid': (8.7, 8.44, 7.86, 7.73, 7.46, 6.83, 6.95, 6.9)},
    'TV_l': {'osffpid': (2.88, 1.46, 0.51, 0.26, 2.79, 1.41, 0.48, 0.25),
             'pid': (2.82, 1.46, 0.58, 0.29, 2.69, 1.29, 0.51, 0.27)},
    'TV_u': {'osffpid': (3.72, 1.79, 0.55, 0.26, 3.37, 1.64, 0.66, 0.33),
             'pid': (3.73, 1.83, 0.72, 0.35, 3.32, 1.64, 0.68, 0.34)},
}

#: OCR doubts of Table 4.1 (spec manipulators 5.1 '(?)', 7 M1): (index, controller, plan, f) -> note
TABLE_4_1_DOUBTS = {
    ('IAE_l', 'osffpid', 'vertical', 1.0): 'spec 7 M1: probably misread (does not fit its RMSE_l; expected ~40)',
    ('IAE_l', 'osffpid', 'circle', 1.0): 'spec 7 M1: probably misread (does not fit its RMSE_l; expected ~30)',
}

#: the text's reduction factors at the 0.5 Hz tuning point (thesis sec. 4.7; spec 5.2: printed as an
#: "RMSE_f" ratio, but they are the PID/OSFFPID RMSE_l ratios of the table, spec 7 M1)
RMSE_L_RATIO_0_5HZ = {'vertical': 3.22, 'circle': 2.96}

#: spec 5.2 / 7 M3: the thesis' OSFFPID RMSE_f is ~24 mm at every condition while its actuator RMSEs map to
#: 3-15 mm at the foot: a constant task-space offset of ~20-24 mm (FK geometry vs the real leg, or the LVDT
#: zero) that an emulator whose forward kinematics matches its own mechanism does not reproduce.
RMSE_F_OFFSET_NOTE = ("thesis RMSE_f ~24 mm for OSFFPID at every condition contains a constant ~20-24 mm "
                      "task-space offset (spec 5.2, 7 M3: FK geometry vs the real leg, or the LVDT zero); the "
                      "emulator's forward kinematics is its own mechanism's, so its RMSE_f (and IAE_f) lack it "
                      "and are not comparable in absolute value: compare the actuator indices and the ratios")
