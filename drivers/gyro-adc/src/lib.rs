//! Sans-IO codec for the locd serial ADC board protocol carrying a rate gyro
