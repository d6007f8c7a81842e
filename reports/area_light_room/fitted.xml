<?xml version="1.0" encoding="utf-8"?>
<!-- area_light_room.xml with fitted materials replaced by phongval_phong (classic): plastic, walls -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="8" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="70" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 1, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.1909859392993735, 0.1909859392993735, 0.1909859392993735" />
            <rgb name="k_s" value="0.0, 0.0, 0.0" />
            <float name="n" value="1.0" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.07223890012086788, 0.09648492168947109, 0.16914760355690936" />
        <rgb name="k_s" value="0.1232785473176205, 0.12749266656096161, 0.14033487567716502" />
        <float name="n" value="12.598067681007322" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.8, 0" />
        <float name="radius" value="0.8" />
        <ref id="plastic" />
    </shape>
    <shape type="rectangle" id="ceiling_light">
        <transform name="to_world">
            <rotate x="1" angle="90" />
            <scale value="0.5" />
            <translate y="3.95" />
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="15, 15, 15" />
        </emitter>
    </shape>
</scene>
